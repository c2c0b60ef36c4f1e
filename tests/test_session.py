"""The experiment session's cell life cycle (ear_force_bringup.session) around its one recorder, without a graph."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from ear_force_bringup import session as session_mod
from ear_force_bringup.graph import recorder_outcome
from ear_force_bringup.session import Session


def _session(monkeypatch: pytest.MonkeyPatch, status: str = '') -> tuple[Session, list[tuple[str, dict]]]:
    """A Session with no graph: operator.present records what the recorder was asked; the recorder reports
    ``status`` ('' : the status the request asks for)."""
    session = object.__new__(Session)
    session.monitor = SimpleNamespace(recorder_status='', newest={})
    session.executor = None
    session.recorder = SimpleNamespace(failed=lambda: {}, failure_report=lambda: '')
    session._bag = None
    asked: list[tuple[str, dict]] = []

    def present(executor: Any, node: Any, target: str, token_param: str, extra: dict) -> tuple[bool, str]:
        asked.append((target, dict(extra)))
        path = extra['bag_path']
        if path:
            session.monitor.recorder_status = f'recording: {path}'
        else:
            session.monitor.recorder_status = status or f'closed: {session_bag}'
        return True, ''

    session_bag = ''

    def open_as(bag: Path) -> None:
        nonlocal session_bag
        session_bag = str(bag)

    monkeypatch.setattr(session_mod.operator, 'present', present)
    session._spin = lambda seconds: None
    session.open_as = open_as
    return session, asked


@pytest.mark.parametrize('disable_fails', [False, True])
def test_a_cell_that_fails_after_its_bag_opened_closes_that_bag(disable_fails: bool, tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """The soak once had five recorders running at once: every cell whose enable was refused left its own. Now a
    failed cell must close its bag (with what it holds), so the next cell can open one."""
    session, asked = _session(monkeypatch)
    bag = tmp_path / 'cell'
    session.open_as(bag)
    calls: list[str] = []

    def disable() -> None:
        calls.append('disable')
        if disable_fails:
            raise RuntimeError('force_controller/enable: no answer within 10 s')

    def record(*_: object) -> dict:
        (bag / 'metadata.yaml').parent.mkdir(parents=True)
        (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
        raise RuntimeError('enable refused: a safety trip is latched')

    session._disable = disable
    session._record_cell = record
    with pytest.raises(RuntimeError, match='enable refused'):
        session._in_bag(bag, {'law': 'pi'}, {}, 1.0)
    assert [a[1]['bag_path'] for a in asked] == [str(bag), '']        # opened, then closed
    assert asked[0][0] == 'recorder' and '"law": "pi"' in asked[0][1]['run_metadata']
    assert calls == ['disable'] and session._bag is None
    session._abandon_bag()                              # nothing left to close: no request
    assert len(asked) == 2


def test_a_cell_that_runs_through_closes_its_bag_only_through_its_own_stop(tmp_path: Path,
                                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    session, asked = _session(monkeypatch)
    bag = tmp_path / 'cell'
    session._record_cell = lambda *_: {'wall_s': 1.0}
    assert session._in_bag(bag, {}, {}, 1.0) == {'wall_s': 1.0}
    assert [a[1]['bag_path'] for a in asked] == [str(bag)] and session._bag == bag


def test_the_close_names_the_newest_stamps_and_insists_on_a_complete_bag(tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    bag = tmp_path / 'cell'
    session, asked = _session(monkeypatch, status=f'closed: {bag} (incomplete: /force/wrench 1 < 2)')
    session._bag = bag
    with pytest.raises(RuntimeError, match=r'recorder: closed: .*cell \(incomplete: /force/wrench 1 < 2\)'):
        session._close_bag({'/force/wrench': 2})
    assert asked == [('recorder', {'close_after': '{"/force/wrench": 2}', 'bag_path': ''})]
    session, asked = _session(monkeypatch)              # closed, but no metadata.yaml: not a complete bag
    session.open_as(bag)
    session._bag = bag
    with pytest.raises(RuntimeError, match='without its metadata.yaml'):
        session._close_bag({})


def test_a_recorder_stopped_after_closing_every_bag_is_counted_not_failed(tmp_path: Path) -> None:
    """The per-node soak's "recorder exited with -15": the recorder logged its closed bag, then hung in its DDS
    teardown and got SIGTERM. metadata.yaml (written at close only) tells that apart from a lost bag."""
    bag = tmp_path / 'bag'
    bag.mkdir()
    assert recorder_outcome({'recorder': 0}, bag) == 0
    assert recorder_outcome({'recorder': -15}, None) == -15            # no bag open: nothing lost
    with pytest.raises(RuntimeError, match=r'the recorder exited with \{.recorder.: -15\} before closing'):
        recorder_outcome({'recorder': -15}, bag)
    with pytest.raises(RuntimeError, match='before closing'):
        recorder_outcome({}, bag)                                      # no recorder at all
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    assert recorder_outcome({'recorder': -15}, bag) == -15


def test_the_launcher_fails_a_run_on_its_recorder_only_when_the_bag_is_not_complete(tmp_path: Path) -> None:
    from ear_force_bringup.launch import failed_nodes

    bag = tmp_path / 'bag'
    bag.mkdir()
    codes = {'membrane_sim': 0, 'force_controller': 0, 'recorder': -15}
    assert failed_nodes(codes, bag) == {'recorder': -15}               # no metadata.yaml: the bag is not complete
    assert failed_nodes({**codes, 'force_controller': 1}, None) == {'force_controller': 1, 'recorder': -15}
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    assert failed_nodes(codes, bag) == {}
    assert failed_nodes({**codes, 'force_controller': 1}, bag) == {'force_controller': 1}
