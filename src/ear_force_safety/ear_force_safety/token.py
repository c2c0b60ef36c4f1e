"""The operator token: who may clear a safety trip and enable the controller (pure, no rclpy).

The DDS of the PyPI wheels has no security plugins, so every process on the ROS
domain can call every service and set every parameter. The two actions that
take the stage from a safe state back to driving it -- clearing a latched trip
(``safety_supervisor``) and enabling the controller (``force_controller``) --
therefore need a secret that only the lab user can read: a random token in a
file of mode 0600 in a directory of mode 0700, owned by the user who runs the
graph. A process of another user cannot read it; a program of the same user
that does not look for it (a stray script, a typo in a shell) does not present
it by accident.

The token is presented as a parameter value (``reset_token``, ``enable_token``;
see :mod:`ear_force_safety.operator`), checked against the file with a
constant-time comparison, never stored (the parameter reads back as a verdict)
and **rotated after every accepted use**: a token seen on the wire (a service
request over DDS can be read by a raw DDS reader on the same machine) is dead
once used. The next use reads the file again.

Where the file is: ``$EAR_FORCE_OPERATOR_TOKEN`` if set (the launcher sets one
per run, in its run folder), else ``~/.ros/ear_force/operator_token``. The first
node that needs it creates it; a file that group or others may read, or that
another user owns, is refused with one line saying how to fix it.
"""

from __future__ import annotations

import hmac
import os
import secrets
import stat
from pathlib import Path

TOKEN_ENV = 'EAR_FORCE_OPERATOR_TOKEN'
"""Environment variable naming the token file."""


class TokenError(RuntimeError):
    """The token file cannot be used; the message says why and what to do."""


def token_path() -> Path:
    """The token file of this process: ``$EAR_FORCE_OPERATOR_TOKEN`` or ``~/.ros/ear_force/operator_token``."""
    env = os.environ.get(TOKEN_ENV)
    if env:
        return Path(env).expanduser()
    return Path.home() / '.ros' / 'ear_force' / 'operator_token'


def _check(path: Path) -> None:
    """Refuse a file that someone else could read or that another user owns."""
    st = path.stat()
    if st.st_uid != os.geteuid():
        raise TokenError(f'{path}: operator token owned by uid {st.st_uid}, not by this user ({os.geteuid()}); '
                         'remove it and restart the graph')
    if stat.S_IMODE(st.st_mode) & 0o077:
        raise TokenError(f'{path}: operator token readable by group or others (mode '
                         f'{stat.S_IMODE(st.st_mode):o}); run: chmod 600 {path}')


def _write(path: Path, token: str) -> None:
    """Write ``token`` atomically (temporary file of mode 0600, then rename)."""
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.{secrets.token_hex(4)}')
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.write(fd, (token + '\n').encode())
    finally:
        os.close(fd)
    os.replace(tmp, path)


def ensure_token(path: Path | None = None) -> Path:
    """Create the token file (directory 0700, file 0600) unless it exists; check it; return its path.

    Raises:
        TokenError: the file exists but is readable by others or owned by another user, or cannot be made.
    """
    path = path or token_path()
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        if not path.exists():
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            except FileExistsError:
                pass                                 # another node made it first
            else:
                try:
                    os.write(fd, (secrets.token_hex(16) + '\n').encode())
                finally:
                    os.close(fd)
        _check(path)
    except OSError as exc:
        raise TokenError(f'{path}: cannot create the operator token ({exc.strerror})') from None
    return path


def read_token(path: Path | None = None) -> str:
    """The current token.

    Raises:
        TokenError: no such file (start the graph first, or set $EAR_FORCE_OPERATOR_TOKEN), unsafe mode, empty.
    """
    path = path or token_path()
    try:
        _check(path)
        token = path.read_text().strip()
    except FileNotFoundError:
        raise TokenError(f'{path}: no operator token (start the graph first, or set ${TOKEN_ENV} to the file '
                         'the graph uses)') from None
    except OSError as exc:
        raise TokenError(f'{path}: cannot read the operator token ({exc.strerror})') from None
    if not token:
        raise TokenError(f'{path}: the operator token file is empty; remove it and restart the graph')
    return token


def verify_and_rotate(presented: str, path: Path | None = None) -> bool:
    """Whether ``presented`` is the current token; if so, replace it by a fresh one (a token works once).

    A missing or unsafe file verifies nothing (False): the action stays refused.
    """
    path = path or token_path()
    try:
        current = read_token(path)
    except TokenError:
        return False
    if not presented or not hmac.compare_digest(presented.encode(), current.encode()):
        return False
    try:
        _write(path, secrets.token_hex(16))
    except OSError:
        pass                                         # still accepted; the old token simply stays valid
    return True
