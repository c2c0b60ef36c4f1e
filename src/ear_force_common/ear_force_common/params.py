"""Parameter schemas and ROS 2 parameter files, read the same way by nodes and offline tools.

A :class:`Schema` is the one source of truth for a component's parameters:
name, unit, default, allowed range, description, and whether it may be
changed while the loop runs. The ROS nodes build their ``ParameterDescriptor``
objects from it and the offline tools validate with it, so they never disagree.

Parameter files are real ROS 2 parameter files (``node: ros__parameters: ...``,
nested keys flattened with dots, the way ``--params-file`` reads them), so the
same ``config/*.yaml`` drives ``ros2 run`` on the lab PC and the offline runner.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml


class ParamError(ValueError):
    """A parameter value, name or file that cannot be used; the message says why."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: what it is, its unit, its default and what values are allowed.

    Args:
        name: dotted parameter name as it appears in ROS (``aitsmfc.sigma1``).
        default: default value (its Python type is the parameter's type).
        unit: SI or paper unit as text (``'N'``, ``'1/s'``, ``'-'``).
        description: one line for a human, with the paper's symbol and equation.
        lo, hi: bounds, or ``None`` for unbounded.
        lo_open, hi_open: whether the bound itself is excluded.
        live: may be changed while the loop runs (else read-only in the node).
        choices: for string parameters, the allowed values.
        per_run: a batch may give one value per run (an array); False for values
            that shape the computation itself (sample time, a discretised model).
    """

    name: str
    default: Any
    unit: str
    description: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    live: bool = True
    choices: tuple[str, ...] = ()
    per_run: bool = True

    def range_text(self) -> str:
        """The allowed range as interval text, e.g. ``(0, 1)`` or ``[0, inf)``."""
        if self.choices:
            return '{' + ', '.join(self.choices) + '}'
        lo = '-inf' if self.lo is None else f'{self.lo:g}'
        hi = 'inf' if self.hi is None else f'{self.hi:g}'
        left = '(' if (self.lo is None or self.lo_open) else '['
        right = ')' if (self.hi is None or self.hi_open) else ']'
        return f'{left}{lo}, {hi}{right}'

    def check(self, value: Any) -> Any:
        """Return ``value`` converted to the parameter's type, or raise :class:`ParamError`.

        A numpy array (or list) of numbers is accepted for numeric parameters:
        that is a batch of values, one per simulated run, each checked.
        """
        if isinstance(self.default, str):
            if not isinstance(value, str):
                raise ParamError(f'{self.name} = {value!r} must be a string, one of {self.range_text()}')
            if self.choices and value not in self.choices:
                raise ParamError(f'{self.name} = {value!r} is unknown; allowed: {self.range_text()}')
            return value
        if isinstance(self.default, bool):
            if not isinstance(value, (bool, np.bool_)):
                raise ParamError(f'{self.name} = {value!r} must be true or false')
            return bool(value)
        if isinstance(value, (list, tuple, np.ndarray)):
            if not self.per_run:
                raise ParamError(f'{self.name} must be one number for the whole batch, got {value!r}')
            arr = np.asarray(value, dtype=float)
            for v in arr.ravel():
                self._check_number(float(v))
            return arr
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ParamError(f'{self.name} = {value!r} must be a number [{self.unit}]')
        if isinstance(self.default, int):
            if float(value) != int(value):
                raise ParamError(f'{self.name} = {value!r} must be a whole number')
            self._check_number(float(value))
            return int(value)
        self._check_number(float(value))
        return float(value)

    def _check_number(self, v: float) -> None:
        if not math.isfinite(v):
            raise ParamError(f'{self.name} = {v!r} must be finite')
        below = self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo)
        above = self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi)
        if below or above:
            raise ParamError(
                f'{self.name} = {v:g} is outside {self.range_text()} [{self.unit}]: {self.description}'
            )


@dataclass(frozen=True)
class Schema:
    """An ordered set of :class:`ParamSpec` for one component (a law, the plant, a profile)."""

    name: str
    specs: tuple[ParamSpec, ...]
    _by_name: dict[str, ParamSpec] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        by_name = {s.name: s for s in self.specs}
        if len(by_name) != len(self.specs):
            raise ValueError(f'schema {self.name} names a parameter twice')
        object.__setattr__(self, '_by_name', by_name)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> ParamSpec:
        try:
            return self._by_name[name]
        except KeyError:
            raise ParamError(
                f'{self.name} has no parameter {name!r}; known: {", ".join(self._by_name)}'
            ) from None

    def names(self) -> list[str]:
        """Parameter names in declaration order."""
        return [s.name for s in self.specs]

    def defaults(self) -> dict[str, Any]:
        """Every parameter at its default."""
        return {s.name: s.default for s in self.specs}

    def resolve(self, overrides: Mapping[str, Any] | None = None, *, strict: bool = True) -> dict[str, Any]:
        """Defaults updated by ``overrides``, every value checked.

        Args:
            overrides: name -> value. Unknown names raise unless ``strict`` is False,
                in which case they are ignored (a parameter file may hold other
                components' parameters too).

        Raises:
            ParamError: an unknown name (strict) or a value out of range.
        """
        values = self.defaults()
        for key, value in (overrides or {}).items():
            if key not in self._by_name:
                if strict:
                    self[key]  # raises with the list of known names
                continue
            values[key] = self._by_name[key].check(value)
        return values


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mappings to dotted keys, as ROS 2 does with parameter files."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def load_ros_params(path: str | Path, node_name: str) -> dict[str, Any]:
    """The parameters a ROS 2 parameter file gives the node ``node_name``.

    Entries under ``/**`` apply to every node and come first; entries under the
    node's own name (with or without a leading ``/``) override them. Nested keys
    are flattened with dots.

    Raises:
        ParamError: the file is missing, is not YAML, or is not a parameter file.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamError(f'{path}: cannot read parameter file ({exc.strerror})') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParamError(f'{path}: not valid YAML ({exc})') from None
    if not isinstance(doc, Mapping):
        raise ParamError(f'{path}: not a ROS 2 parameter file (expected "node: ros__parameters: ...")')
    params: dict[str, Any] = {}
    bare = node_name.lstrip('/')
    for key in ('/**', bare, '/' + bare):
        entry = doc.get(key)
        if entry is None:
            continue
        if not isinstance(entry, Mapping) or 'ros__parameters' not in entry:
            raise ParamError(f'{path}: entry {key!r} has no "ros__parameters" mapping')
        params.update(flatten(entry['ros__parameters'] or {}))
    return params


def find_config(name: str) -> Path:
    """Locate ``config/<name>`` of this workspace.

    Looks in ``$EAR_FORCE_CONFIG_DIR`` if set, then walks up from the current
    directory and from this file (a source checkout or a ``--symlink-install``).

    Raises:
        ParamError: no such file in any of those places.
    """
    import os

    candidates: list[Path] = []
    env = os.environ.get('EAR_FORCE_CONFIG_DIR')
    if env:
        candidates.append(Path(env) / name)
    for start in (Path.cwd(), Path(__file__).resolve()):
        for parent in (start, *start.parents):
            candidates.append(parent / 'config' / name)
    for cand in candidates:
        if cand.is_file():
            return cand
    raise ParamError(
        f'config/{name} not found (set EAR_FORCE_CONFIG_DIR or run from the workspace)'
    )
