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
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml


class ParamError(ValueError):
    """A parameter value, name or file that cannot be used; the message says why.

    Args:
        message: one line for the user: what was wrong, with which value, what is allowed.
        name: the parameter the error is about, when there is one (``force_limit_n``); the node
            plumbing uses it to name the parameter file and node the value came from.
    """

    def __init__(self, message: str, *, name: str | None = None) -> None:
        super().__init__(message)
        self.name = name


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
                raise ParamError(f'{self.name} = {value!r} must be a string, one of {self.range_text()}',
                                 name=self.name)
            if self.choices and value not in self.choices:
                raise ParamError(f'{self.name} = {value!r} is unknown; allowed: {self.range_text()}', name=self.name)
            return value
        if isinstance(self.default, bool):
            if not isinstance(value, (bool, np.bool_)):
                raise ParamError(f'{self.name} = {value!r} must be true or false', name=self.name)
            return bool(value)
        if isinstance(value, (list, tuple, np.ndarray)):
            if not self.per_run:
                raise ParamError(f'{self.name} must be one number for the whole batch, got {value!r}',
                                 name=self.name)
            arr = np.asarray(value, dtype=float)
            for v in arr.ravel():
                self._check_number(float(v))
            return arr
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ParamError(f'{self.name} = {value!r} must be a number [{self.unit}]', name=self.name)
        if isinstance(self.default, int):
            if float(value) != int(value):
                raise ParamError(f'{self.name} = {value!r} must be a whole number', name=self.name)
            self._check_number(float(value))
            return int(value)
        self._check_number(float(value))
        return float(value)

    def _check_number(self, v: float) -> None:
        if not math.isfinite(v):
            raise ParamError(f'{self.name} = {v!r} must be finite', name=self.name)
        below = self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo)
        above = self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi)
        if below or above:
            raise ParamError(
                f'{self.name} = {v:g} is outside {self.range_text()} [{self.unit}]: {self.description}',
                name=self.name)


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


@dataclass(frozen=True)
class Section:
    """One node section of a ROS 2 parameter file.

    Args:
        name: the node key as written (``safety_supervisor``, ``/**``, ``lab/membrane_sim``).
        pattern: the same as rcl matches it against a node's fully qualified name: with a
            leading ``/``; ``/*`` is one name token, ``/**`` any number of them.
        params: the section's ``ros__parameters``, nested keys flattened with dots.
    """

    name: str
    pattern: str
    params: dict[str, Any]

    def matches(self, node_fqn: str) -> bool:
        """Whether rcl gives this section to the node ``node_fqn`` (``/safety_supervisor``; a bare name is rooted)."""
        return section_matches(self.pattern, node_fqn)


def section_matches(pattern: str, node_fqn: str) -> bool:
    """Whether a parameter-file node key applies to a node, the way rclpy matches them.

    ``pattern`` and ``node_fqn`` get a leading ``/`` if they lack one; in ``pattern``, ``/*``
    matches one name token and ``/**`` any number of them (``/**`` is every node).
    """
    pattern = pattern if pattern.startswith('/') else '/' + pattern
    fqn = node_fqn if node_fqn.startswith('/') else '/' + node_fqn
    regex = re.escape(pattern).replace(r'/\*\*', r'(/\w+)*').replace(r'/\*', r'(/\w+)')
    return re.fullmatch(regex, fqn) is not None


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error as one line: the problem and where."""
    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem_mark is not None:
        mark = exc.problem_mark
        return f'{exc.problem or exc.context or "syntax error"} at line {mark.line + 1}, column {mark.column + 1}'
    return ' '.join(str(exc).split())


def read_param_file(path: str | Path) -> list[Section]:
    """Every node section of a ROS 2 parameter file, in file order (later sections win, as in rcl).

    Node keys may nest (``/**: {safety_supervisor: {ros__parameters: ...}}`` or ``ns: {node: ...}``),
    as rcl allows; an empty file has no sections.

    Raises:
        ParamError: the file is missing or unreadable, is not YAML, or is not a parameter file
            (one line naming the file, and the node key where there is one).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamError(f'{path}: cannot read parameter file ({exc.strerror})') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParamError(f'{path}: not valid YAML ({_yaml_problem(exc)})') from None
    if doc is None:
        return []
    if not isinstance(doc, Mapping):
        raise ParamError(f'{path}: not a ROS 2 parameter file (expected "node: ros__parameters: ...")')
    sections: list[Section] = []

    def walk(tree: Mapping[Any, Any], parts: list[str]) -> None:
        for key, value in tree.items():
            key = str(key)
            if key == 'ros__parameters' and parts:
                if value is not None and not isinstance(value, Mapping):
                    raise ParamError(f'{path}: {"/".join(parts)}: "ros__parameters" must be a mapping of names '
                                     f'to values, got {value!r}')
                name = '/'.join(parts)
                pattern = '/' + '/'.join(p.strip('/') for p in parts)
                sections.append(Section(name, pattern, flatten(value or {})))
            elif isinstance(value, Mapping):
                walk(value, [*parts, key])
            else:
                where = '/'.join([*parts, key])
                raise ParamError(f'{path}: entry {where!r} has no "ros__parameters" mapping '
                                 f'(expected "node: ros__parameters: name: value")')

    walk(doc, [])
    return sections


def load_ros_params(path: str | Path, node_name: str) -> dict[str, Any]:
    """The parameters a ROS 2 parameter file gives the node ``node_name``.

    ``node_name`` is a bare name (``safety_supervisor``) or a fully qualified one
    (``/lab/safety_supervisor``). Every section that rcl would give the node applies, in file
    order: ``/**`` and other wildcards, the node's own name with or without a leading ``/``.
    Nested keys are flattened with dots.

    Raises:
        ParamError: the file is missing, is not YAML, or is not a parameter file.
    """
    params: dict[str, Any] = {}
    for section in read_param_file(path):
        if section.matches(node_name):
            params.update(section.params)
    return params


CONFIG_PACKAGE = 'ear_force_common'
"""The package that installs the workspace's config/ (as share/<it>/config; src/ear_force_common/setup.py)."""


def installed_config_dir() -> Path | None:
    """share/ear_force_common/config from the ament index (a sourced install), or None (no index, not installed)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return None
    try:
        path = Path(get_package_share_directory(CONFIG_PACKAGE)) / 'config'
    except (PackageNotFoundError, ValueError, LookupError):
        return None
    return path if path.is_dir() else None


def find_config(name: str) -> Path:
    """Locate ``config/<name>``.

    In this order: ``$EAR_FORCE_CONFIG_DIR`` if set; a ``config/`` above the current directory (a
    workspace the user runs from); the installed copy, ``share/ear_force_common/config`` through the
    ament index (a plain ``colcon build`` on the lab PC, from any directory); a ``config/`` above
    this file (a source checkout or a ``--symlink-install``).

    Raises:
        ParamError: no such file in any of those places (the message lists them).
    """
    import os

    candidates: list[Path] = []
    env = os.environ.get('EAR_FORCE_CONFIG_DIR')
    if env:
        candidates.append(Path(env) / name)
    cwd = Path.cwd()
    candidates += [parent / 'config' / name for parent in (cwd, *cwd.parents)]
    share = installed_config_dir()
    if share is not None:
        candidates.append(share / name)
    here = Path(__file__).resolve()
    candidates += [parent / 'config' / name for parent in here.parents]
    for cand in candidates:
        if cand.is_file():
            return cand
    where = 'EAR_FORCE_CONFIG_DIR, ' if env else ''
    raise ParamError(
        f'config/{name} not found (looked in {where}config/ above {cwd}, '
        f'{share if share is not None else "the ament index (share/" + CONFIG_PACKAGE + "/config: not installed)"}'
        f' and config/ above {here.parent}; set EAR_FORCE_CONFIG_DIR, source the install, or run from the workspace)'
    )
