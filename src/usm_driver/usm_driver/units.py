"""The controller's units <-> SI: the one place usm_driver converts them.

ROS side: SI (m, m/s, V). Controller side:

* **GCS position** (``POS?``, ``MOV``, ``TMN?``/``TMX?``) in **mm** for the M-663
  (its PI stage database entry uses mm; check with ``qPUN``/``PUN?`` on the
  controller, unverified here). The ROS position is
  ``sign * (pos_mm - zero_mm) / 1000``: ``zero_mm`` is where the driver puts 0 m
  (the position at configure by default) and ``sign`` makes "positive towards the
  membrane" true for the way the device is mounted.
* **GCS velocity** (``VEL?``) in mm/s.
* **SMO** (open-loop control value, ``SMO``/``SMO?``) in controller counts,
  -32767..32767 for full negative/positive drive. The driver maps the command's
  +-10 V (the C-867 analog input range the paper drives) linearly onto that
  range: ``counts = round(v / 10 V * 32767)``. That the C-867 scales its analog
  input onto the same drive is an assumption, unverified on hardware.
* **Encoder counts** (daq path: the DAQ's quadrature counter, X4 decoding) times
  the stage's resolution per count (0.1 um for the M-663's linear encoder, the
  same value config/membrane_sim.yaml's encoder uses; unverified for the exact
  encoder variant).
"""

from __future__ import annotations

from ear_force_common.units import m_from_mm, mm_from_m

SMO_FULL_SCALE = 32767
"""SMO counts at full drive (the C-867's open-loop control value range is +-32767)."""
ANALOG_FULL_SCALE_V = 10.0
"""The C-867 analog input range (+-10 V), the command's range."""
ENCODER_RESOLUTION_M = 1e-7
"""Default M-663 encoder resolution per count after X4 decoding: 0.1 um."""


def smo_from_volts(voltage_v: float) -> int:
    """An analog-input voltage as the equivalent SMO control value (clipped to +-32767)."""
    counts = round(voltage_v / ANALOG_FULL_SCALE_V * SMO_FULL_SCALE)
    return max(-SMO_FULL_SCALE, min(SMO_FULL_SCALE, counts))


def volts_from_smo(counts: float) -> float:
    """An SMO control value as the equivalent analog-input voltage."""
    return counts / SMO_FULL_SCALE * ANALOG_FULL_SCALE_V


def m_from_gcs(pos_mm: float, zero_mm: float = 0.0, sign: int = 1) -> float:
    """A GCS position [mm] as the ROS position [m] (``sign`` +-1, ``zero_mm`` maps to 0 m)."""
    return sign * m_from_mm(pos_mm - zero_mm)


def gcs_from_m(position_m: float, zero_mm: float = 0.0, sign: int = 1) -> float:
    """A ROS position [m] as the GCS position [mm] (inverse of :func:`m_from_gcs`)."""
    return zero_mm + sign * mm_from_m(position_m)


def m_per_s_from_gcs(vel_mm_s: float) -> float:
    """A GCS velocity [mm/s] as m/s (magnitude; the sign convention is the caller's)."""
    return m_from_mm(vel_mm_s)


def m_from_counts(counts: float, resolution_m: float = ENCODER_RESOLUTION_M, zero_counts: float = 0.0,
                  sign: int = 1) -> float:
    """Encoder counts as the ROS position [m]."""
    return sign * (counts - zero_counts) * resolution_m
