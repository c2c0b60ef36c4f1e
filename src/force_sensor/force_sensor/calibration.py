"""FS1500NS calibration: ADC counts (or volts) to newtons, and the per-unit calibration file.

The chain, from what the backend delivers to force::

    v_adc    = counts * adc.volts_per_count          (serial backend; the DAQ delivers v_adc itself)
    v_sensor = v_adc / amplifier.gain                (the sensor's bridge output)
    grams    = polarity * (1000 v_sensor - offset_mv) / sensitivity_mv_per_g
    newtons  = grams * N_PER_GRAM_FORCE

Honeywell FS1500NS datasheet values (the defaults, and what a unit's file is checked against):
0 to 1500 g full scale, 0.12 mV/g typical sensitivity at 5 V excitation (ratiometric: it
scales with the excitation), null offset within +-15 mV, repeatability +-10 g at 300 g.

A per-unit calibration file is plain YAML (not a ROS parameter file: it belongs to the
sensor, not to a node), see ``config/calibration/fs1500ns_example.yaml``::

    serial_number: FS1500NS-0001
    date: 2026-12-14
    sensor: {excitation_v: 5.0, sensitivity_mv_per_g: 0.1187, offset_mv: -3.2, polarity: 1}
    amplifier: {gain: 16.0}
    adc: {volts_per_count: 5.9604645e-07, min_count: -8388608, max_count: 8388607}
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

N_PER_GRAM_FORCE = 9.80665e-3
"""1 gram-force in newtons (standard gravity 9.80665 m/s^2). The one place grams become newtons."""

FS1500NS_FULL_SCALE_G = 1500.0
FS1500NS_SENSITIVITY_MV_PER_G = 0.12      # typical, at 5 V excitation
FS1500NS_EXCITATION_V = 5.0
FS1500NS_NULL_OFFSET_MV = 15.0            # |null offset| <= 15 mV
FS1500NS_REPEATABILITY_G = 10.0           # +-10 g at 300 g
FS1500NS_FULL_SCALE_N = FS1500NS_FULL_SCALE_G * N_PER_GRAM_FORCE   # 14.71 N


class CalibrationError(ValueError):
    """A calibration file that cannot be used; the message is one line naming the file and the problem."""


@dataclass(frozen=True)
class Calibration:
    """One sensor unit + amplifier + ADC: everything that turns a reading into newtons.

    Args:
        serial_number: the sensor's serial number (also the diagnostics hardware_id).
        date: when this unit was calibrated (ISO date).
        sensitivity_mv_per_g: bridge output per gram at ``excitation_v`` (datasheet 0.12 typical).
        excitation_v: the bridge excitation the sensitivity was measured at.
        offset_mv: the bridge output at no load (datasheet: within +-15 mV).
        polarity: +1 if pushing the tool on the membrane raises the reading, -1 if the wiring inverts it.
        full_scale_g: the sensor's rated range (1500 g).
        amplifier_gain: voltage gain between the bridge and the ADC input (an ADC's PGA counts here).
        adc_volts_per_count: ADC scale, volts at the ADC input per code (serial backend).
        adc_min_count, adc_max_count: the ADC's rails: a code there means saturation.
        source: where it was loaded from (for messages).
    """

    serial_number: str
    date: str
    sensitivity_mv_per_g: float = FS1500NS_SENSITIVITY_MV_PER_G
    excitation_v: float = FS1500NS_EXCITATION_V
    offset_mv: float = 0.0
    polarity: int = 1
    full_scale_g: float = FS1500NS_FULL_SCALE_G
    amplifier_gain: float = 1.0
    adc_volts_per_count: float = 5.0 / 2 ** 23
    adc_min_count: int = -(2 ** 23)
    adc_max_count: int = 2 ** 23 - 1
    source: str = '<defaults>'

    def __post_init__(self) -> None:
        def bad(what: str) -> CalibrationError:
            return CalibrationError(f'{self.source}: {what}')

        for name in ('sensitivity_mv_per_g', 'excitation_v', 'full_scale_g', 'amplifier_gain', 'adc_volts_per_count'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise bad(f'{name} = {v!r} must be a positive number')
        # A sensitivity far from the datasheet's (scaled to the excitation) is a typo, not a unit.
        nominal = FS1500NS_SENSITIVITY_MV_PER_G * self.excitation_v / FS1500NS_EXCITATION_V
        if not 0.5 * nominal <= self.sensitivity_mv_per_g <= 1.5 * nominal:
            raise bad(f'sensitivity_mv_per_g = {self.sensitivity_mv_per_g:g} is not within 50 % of the '
                      f'FS1500NS typical {nominal:g} mV/g at {self.excitation_v:g} V excitation')
        limit = FS1500NS_NULL_OFFSET_MV * self.excitation_v / FS1500NS_EXCITATION_V
        if not (isinstance(self.offset_mv, (int, float)) and abs(self.offset_mv) <= 2 * limit):
            raise bad(f'offset_mv = {self.offset_mv!r} is beyond twice the datasheet null offset (+-{limit:g} mV)')
        if self.polarity not in (1, -1):
            raise bad(f'polarity = {self.polarity!r} must be 1 or -1')
        if not (isinstance(self.adc_min_count, int) and isinstance(self.adc_max_count, int)
                and self.adc_min_count < self.adc_max_count):
            raise bad(f'adc min_count {self.adc_min_count!r} / max_count {self.adc_max_count!r} must be integers, '
                      'min < max')
        if not self.serial_number:
            raise bad('serial_number is empty')

    # -- conversions -------------------------------------------------------------------------------
    @property
    def newtons_per_volt(self) -> float:
        """Force per volt at the ADC input [N/V] (the slope of the chain)."""
        return self.polarity * 1000.0 / (self.amplifier_gain * self.sensitivity_mv_per_g) * N_PER_GRAM_FORCE

    @property
    def offset_n(self) -> float:
        """The force the null offset alone would read as, before it is subtracted [N]."""
        return self.polarity * self.offset_mv / self.sensitivity_mv_per_g * N_PER_GRAM_FORCE

    @property
    def full_scale_n(self) -> float:
        """The sensor's rated range in newtons."""
        return self.full_scale_g * N_PER_GRAM_FORCE

    def newtons_from_volts(self, v_adc: Any) -> Any:
        """Force [N] from volts at the ADC input (scalar or numpy array)."""
        return np.asarray(v_adc, dtype=float) * self.newtons_per_volt - self.offset_n

    def newtons_from_counts(self, counts: Any) -> Any:
        """Force [N] from ADC codes (scalar or numpy array)."""
        return self.newtons_from_volts(np.asarray(counts, dtype=float) * self.adc_volts_per_count)

    def volts_from_newtons(self, force_n: Any) -> Any:
        """The ADC input voltage a force produces (the inverse of :meth:`newtons_from_volts`)."""
        return (np.asarray(force_n, dtype=float) + self.offset_n) / self.newtons_per_volt

    def counts_from_newtons(self, force_n: Any) -> Any:
        """The ADC code a force produces, rounded and clipped to the rails (what a real ADC does)."""
        counts = np.rint(self.volts_from_newtons(force_n) / self.adc_volts_per_count)
        return np.clip(counts, self.adc_min_count, self.adc_max_count).astype(np.int64)

    def at_rail(self, counts: Any) -> Any:
        """True where an ADC code is at (or beyond) a rail."""
        c = np.asarray(counts)
        return (c <= self.adc_min_count) | (c >= self.adc_max_count)

    # -- files -------------------------------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | Path) -> Calibration:
        """Load a per-unit calibration file (YAML, layout in the module docstring).

        Raises:
            CalibrationError: missing file, not YAML, a missing or unknown key, a bad value;
                one line naming the file.
        """
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
        except OSError as exc:
            raise CalibrationError(f'{path}: cannot read calibration file ({exc.strerror})') from None
        except yaml.YAMLError as exc:
            first = str(exc).splitlines()[0] if str(exc) else 'parse error'
            raise CalibrationError(f'{path}: not valid YAML ({first})') from None
        if not isinstance(doc, Mapping):
            raise CalibrationError(f'{path}: not a calibration file (expected a mapping with serial_number, '
                                   'date, sensor, amplifier, adc)')
        return cls.from_dict(doc, source=str(path))

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], source: str = '<dict>') -> Calibration:
        """Build from the file's mapping (see :meth:`from_file`)."""
        layout = {
            'serial_number': None, 'date': None,
            'sensor': {'sensitivity_mv_per_g': 'sensitivity_mv_per_g', 'excitation_v': 'excitation_v',
                       'offset_mv': 'offset_mv', 'polarity': 'polarity', 'full_scale_g': 'full_scale_g',
                       'model': None},
            'amplifier': {'gain': 'amplifier_gain'},
            'adc': {'volts_per_count': 'adc_volts_per_count', 'min_count': 'adc_min_count',
                    'max_count': 'adc_max_count'},
        }
        kwargs: dict[str, Any] = {'source': source}
        for key, value in doc.items():
            if key not in layout:
                raise CalibrationError(f'{source}: unknown key {key!r}; known: {", ".join(layout)}')
            sub = layout[key]
            if sub is None:
                kwargs[key] = value
                continue
            if not isinstance(value, Mapping):
                raise CalibrationError(f'{source}: {key!r} must be a mapping of {", ".join(sub)}')
            for k, v in value.items():
                if k not in sub:
                    raise CalibrationError(f'{source}: unknown key {key}.{k}; known: {", ".join(sub)}')
                if sub[k] is not None:
                    kwargs[sub[k]] = v
        for required in ('serial_number', 'date'):
            if required not in kwargs:
                raise CalibrationError(f'{source}: {required} is missing')
        for k in ('sensitivity_mv_per_g', 'offset_mv', 'amplifier_gain', 'adc_volts_per_count'):
            if k not in kwargs:
                raise CalibrationError(f'{source}: {k.replace("amplifier_", "amplifier.").replace("adc_", "adc.")} '
                                       'is missing (per-unit values have no default)')
        kwargs['serial_number'] = str(kwargs['serial_number'])
        date = kwargs['date']
        if isinstance(date, dt.date):
            date = date.isoformat()
        try:
            dt.date.fromisoformat(str(date))
        except ValueError:
            raise CalibrationError(f'{source}: date = {date!r} is not an ISO date (YYYY-MM-DD)') from None
        kwargs['date'] = str(date)
        for k in ('sensitivity_mv_per_g', 'excitation_v', 'offset_mv', 'full_scale_g', 'amplifier_gain',
                  'adc_volts_per_count'):
            if k in kwargs:
                v = kwargs[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise CalibrationError(f'{source}: {k} = {v!r} must be a number')
                kwargs[k] = float(v)
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in kwargs.items() if k in known})

    def summary(self) -> str:
        """One line for the log."""
        return (f'{self.serial_number} (calibrated {self.date}, {self.source}): {self.sensitivity_mv_per_g:g} mV/g '
                f'at {self.excitation_v:g} V, offset {self.offset_mv:g} mV, gain {self.amplifier_gain:g}, '
                f'{self.newtons_per_volt * 1e3:.4g} mN/V at the ADC')
