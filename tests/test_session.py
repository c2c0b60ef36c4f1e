"""The experiment session's cell life cycle (ear_force_bringup.session), without a graph."""

from __future__ import annotations

from pathlib import Path

import pytest

from ear_force_bringup.session import Session, recorder_outcome


class FakeRecorder:
    def __init__(self) -> None:
        self.started = self.stopped = 0

    def start(self) -> None:
        self.started += 1

    def stop(self) -> dict[str, int]:
        self.stopped += 1
        return {'recorder': 0}


@pytest.mark.parametrize('disable_fails', [False, True])
def test_a_cell_that_fails_after_its_recorder_started_stops_that_recorder(disable_fails: bool) -> None:
    """The soak once had five recorders running at once: every cell whose enable was refused left its own."""
    session = object.__new__(Session)              # no graph: only the recorder's life cycle is under test
    session.recorder = FakeRecorder()
    calls: list[str] = []

    def disable() -> None:
        calls.append('disable')
        if disable_fails:
            raise RuntimeError('force_controller/enable: no answer within 10 s')

    def record(*_: object) -> dict:
        raise RuntimeError('enable refused: a safety trip is latched')

    session._disable = disable
    session._record_cell = record
    recorder = session.recorder
    with pytest.raises(RuntimeError, match='enable refused'):
        session._start_recorded({}, Path('.'), 1.0)
    assert recorder.started == recorder.stopped == 1 and session.recorder is None and calls == ['disable']
    session._abandon_recorder()                    # nothing left to stop: no error
    assert recorder.stopped == 1


def test_a_cell_that_runs_through_keeps_its_recorder_for_its_own_stop() -> None:
    session = object.__new__(Session)
    session.recorder = FakeRecorder()
    session._record_cell = lambda *_: {'wall_s': 1.0}
    assert session._start_recorded({}, Path('.'), 1.0) == {'wall_s': 1.0}
    assert session.recorder.started == 1 and session.recorder.stopped == 0


def test_a_recorder_stopped_after_closing_its_bag_is_counted_not_failed(tmp_path: Path) -> None:
    """The per-node soak's "recorder exited with -15": the recorder logged its closed bag, then hung in its DDS
    teardown and got SIGTERM. metadata.yaml (written at close only) tells that apart from a lost bag."""
    bag = tmp_path / 'bag'
    bag.mkdir()
    assert recorder_outcome({'recorder': 0}, bag, tmp_path) == 0
    with pytest.raises(RuntimeError, match=r'the recorder exited with \{.recorder.: -15\} before closing its bag'):
        recorder_outcome({'recorder': -15}, bag, tmp_path)
    with pytest.raises(RuntimeError, match='before closing its bag'):
        recorder_outcome({}, bag, tmp_path)                 # no recorder at all
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    assert recorder_outcome({'recorder': -15}, bag, tmp_path) == -15
    assert recorder_outcome({'recorder': 0}, bag, tmp_path) == 0
