"""Which ``nidaqmx`` the daq backends talk to: NI's, or the fake NI rig's stand-in. No rclpy.

The drivers' ``daq.nidaqmx_module`` parameter names it; only the names in
:data:`NIDAQMX_MODULES` are accepted (a parameter never imports arbitrary code).
``ear_force_fakes.fake_nidaqmx`` talks to ``python -m ear_force_fakes.fake_ni_rig``
(CI runs the hardware graph profile on it); the driver packages never import it themselves.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .params import ParamError, ParamSpec

NIDAQMX_MODULES = ('nidaqmx', 'ear_force_fakes.fake_nidaqmx')
NIDAQMX_MODULE_HELP = ("the nidaqmx API the daq backend uses: nidaqmx (NI's, the real board) or "
                       'ear_force_fakes.fake_nidaqmx (the fake NI rig of CI and the bench without hardware)')
NIDAQMX_MODULE_SPEC = ParamSpec('daq.nidaqmx_module', 'nidaqmx', '-', NIDAQMX_MODULE_HELP, choices=NIDAQMX_MODULES,
                                live=False)
"""The ``daq.nidaqmx_module`` parameter of both drivers (usm_driver, force_sensor)."""


def import_nidaqmx(name: str) -> ModuleType:
    """The module ``name`` (one of :data:`NIDAQMX_MODULES`); ParamError with one line otherwise."""
    if name not in NIDAQMX_MODULES:
        raise ParamError(f'daq.nidaqmx_module = {name!r}; allowed: {", ".join(NIDAQMX_MODULES)}')
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise ParamError(f'daq.nidaqmx_module = {name!r} cannot be imported ({exc}); pip install nidaqmx') from None
