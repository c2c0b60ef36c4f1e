"""The docs that are generated from code are current."""

from __future__ import annotations

from pathlib import Path

from ear_force_common.interfaces import markdown

ROOT = Path(__file__).resolve().parents[1]


def test_interface_table_is_current() -> None:
    doc = (ROOT / 'docs' / 'interfaces.md').read_text()
    assert markdown() in doc, 'docs/interfaces.md is stale: regenerate with python -m ear_force_common.interfaces'
