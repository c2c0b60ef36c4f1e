"""An open-loop voltage sequence that force_controller plays instead of its law: a stage identification run.

The stage is identified before any contact (docs/hardware.md, step 6): an excitation voltage (a chirp
or a PRBS, ``python -m force_analysis.identify --write-excitation FILE``) is played into the stage
while the encoder is recorded, and ``python -m force_analysis.identify BAG`` fits eq. (2)/(48) to it.
Only force_controller may command the stage (the one-commander rule of docs/safety.md), so the
excitation is played by it: with ``excitation_file`` set, each step outputs the next sample of the
file instead of the law's command, from the first step after ``enabled`` turns true, and 0 V after
its end. The guard's clamp and limits and the supervisor still act on every sample.

The file: one voltage per line (text; ``#`` comments allowed) at the graph's 1 kHz. Refused with
one line naming the file: missing, not numbers, not finite, fewer than :data:`MIN_SAMPLES`, or
a value beyond :data:`EXCITATION_LIMIT_V`. Plain numpy, no rclpy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ear_force_common.params import ParamError

EXCITATION_LIMIT_V = 2.0
"""The largest excitation voltage accepted [V]: an identification run moves a free stage a millimetre
or two (the chirp stays below 1 V); more is a file error, not an excitation."""
MIN_SAMPLES = 1000


def load_excitation(path: str | Path) -> np.ndarray:
    """The volts of an excitation file; ParamError with one line for anything else."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ParamError(f'excitation_file {p}: cannot read it ({exc.strerror or exc})') from None
    values = []
    for i, line in enumerate(text.splitlines(), 1):
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        try:
            values.append(float(line))
        except ValueError:
            raise ParamError(f'excitation_file {p}, line {i}: {line[:40]!r} is not a number') from None
    u = np.asarray(values, dtype=float)
    if u.size < MIN_SAMPLES:
        raise ParamError(f'excitation_file {p}: {u.size} samples, fewer than {MIN_SAMPLES} (1 s at 1 kHz)')
    if not np.all(np.isfinite(u)):
        raise ParamError(f'excitation_file {p}: sample {int(np.argmin(np.isfinite(u))) + 1} is not finite')
    if np.max(np.abs(u)) > EXCITATION_LIMIT_V:
        raise ParamError(f'excitation_file {p}: {float(np.max(np.abs(u))):.3g} V exceeds the '
                         f'{EXCITATION_LIMIT_V:g} V an excitation may use')
    return u


def write_excitation(path: str | Path, u_v: np.ndarray, description: str = '') -> None:
    """Write ``u_v`` as an excitation file (one value per line, full float precision)."""
    head = ''.join(f'# {line}\n' for line in description.splitlines())
    Path(path).write_text(head + ''.join(f'{float(v)!r}\n' for v in u_v))


class ExcitationPlayer:
    """Sample k of the sequence from its start; 0 V before the start and after the end."""

    def __init__(self, u_v: np.ndarray) -> None:
        self.u = [float(v) for v in u_v]
        self.k = -1
        self.finished = False

    def start(self) -> None:
        """The next :meth:`next` returns the first sample."""
        self.k, self.finished = -1, False

    def next(self) -> float:
        """The next sample [V] (0 after the end, :attr:`finished` then true)."""
        self.k += 1
        if self.k < len(self.u):
            return self.u[self.k]
        self.finished = True
        return 0.0

    @property
    def just_finished(self) -> bool:
        """The last :meth:`next` was the first one past the end."""
        return self.k == len(self.u)
