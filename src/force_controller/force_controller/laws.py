"""The registry of force laws: one name per law, as the ``law`` parameter selects them."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ear_force_common.params import ParamError, Schema

from .aitsmfc import Aitsmfc
from .core import ForceLaw
from .cs_itsmfc import CsItsmfc
from .mb_itsmfc import MbItsmfc
from .mf_itsmfc import MfItsmfc
from .pi_dob import PiDob

LAWS: dict[str, type[ForceLaw]] = {
    'pi': PiDob,
    'mb_itsmfc': MbItsmfc,
    'mf_itsmfc': MfItsmfc,
    'aitsmfc': Aitsmfc,
    'cs_itsmfc': CsItsmfc,
}
"""Law name -> class: the paper's four in its order (PI, eq. (49), eq. (50), eq. (47)), then ours (CS.2)."""

LAW_NAMES: tuple[str, ...] = tuple(LAWS)

LAW_LABELS: dict[str, str] = {
    'pi': 'PI+DOB',
    'mb_itsmfc': 'MBITSMFC (49)',
    'mf_itsmfc': 'MFITSMFC (50)',
    'aitsmfc': 'AITSMFC (47)',
    'cs_itsmfc': 'CS-ITSMFC (ours)',
}


def law_schema(name: str) -> Schema:
    """The parameter schema of law ``name``."""
    return law_class(name).schema


def law_class(name: str) -> type[ForceLaw]:
    """The class of law ``name``; raises ParamError naming the known laws."""
    try:
        return LAWS[name]
    except KeyError:
        raise ParamError(f'law = {name!r} is unknown; allowed: {", ".join(LAWS)}') from None


def make_law(name: str, params: Mapping[str, Any] | None = None, batch: int | None = None) -> ForceLaw:
    """Build law ``name`` with ``params`` (its own, un-prefixed names) over Table I defaults."""
    return law_class(name)(params, batch=batch)


def law_params_from_ros(flat: Mapping[str, Any], name: str) -> dict[str, Any]:
    """The law's own parameters out of a flat ROS parameter dict (``<law>.<param>`` keys)."""
    prefix = name + '.'
    return {k[len(prefix):]: v for k, v in flat.items() if k.startswith(prefix)}
