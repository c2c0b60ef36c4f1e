"""The operator token (ear_force_safety.token): created private, refused when others could read it, used once."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from ear_force_safety.token import TOKEN_ENV, TokenError, ensure_token, read_token, token_path, verify_and_rotate


def test_created_private_and_found_through_the_environment(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / 'dir' / 'operator_token'
    monkeypatch.setenv(TOKEN_ENV, str(path))
    assert token_path() == path
    assert ensure_token() == path
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    token = read_token()
    assert len(token) == 32 and int(token, 16) >= 0
    assert ensure_token() == path and read_token() == token          # a second node keeps the same token


def test_default_path_is_under_the_users_ros_home(monkeypatch) -> None:
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    assert token_path() == Path.home() / '.ros' / 'ear_force' / 'operator_token'


def test_a_token_works_once_and_a_wrong_one_never(tmp_path: Path) -> None:
    path = ensure_token(tmp_path / 'operator_token')
    token = read_token(path)
    assert not verify_and_rotate('', path)
    assert not verify_and_rotate(token[:-1] + ('0' if token[-1] != '0' else '1'), path)
    assert read_token(path) == token                                  # a wrong one rotates nothing
    assert verify_and_rotate(token, path)
    fresh = read_token(path)
    assert fresh != token and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert not verify_and_rotate(token, path), 'a used token was accepted again'
    assert verify_and_rotate(fresh, path)


def test_a_file_others_can_read_is_refused_with_the_fix(tmp_path: Path) -> None:
    path = ensure_token(tmp_path / 'operator_token')
    token = read_token(path)
    os.chmod(path, 0o644)
    with pytest.raises(TokenError, match=r'readable by group or others \(mode 644\); run: chmod 600'):
        read_token(path)
    with pytest.raises(TokenError, match='readable by group or others'):
        ensure_token(path)
    assert not verify_and_rotate(token, path)                         # refused, not accepted


def test_missing_file_says_what_to_do(tmp_path: Path) -> None:
    with pytest.raises(TokenError, match=r'no operator token \(start the graph first'):
        read_token(tmp_path / 'nothing')
    assert not verify_and_rotate('abc', tmp_path / 'nothing')
