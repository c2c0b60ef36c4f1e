"""rclpy plumbing shared by every node: QoS, stamps, parameters from schemas, diagnostics, spinning.

The rclpy side of ear_force_common (its pure modules: interfaces, params, realtime, cdr); the cores never
import it, and nothing in ear_force_common imports this package.

Spinning: rclpy 7.1.6's ``rclpy.experimental.EventsExecutor`` costs about half
the CPU of the SingleThreadedExecutor at 1 kHz, but its ``spin()`` ignores
SIGINT/SIGTERM, it hangs if a callback raises or calls ``shutdown()``, and
``spin_until_future_complete`` without a timeout never returns. :func:`spin`
therefore loops on ``spin_until_future_complete(future, timeout_sec=0.2)``
while ``rclpy.ok()``, and :func:`guarded` wraps every callback so that an
exception is logged, counted as a node failure, and ends the spin loop
instead of reaching the executor.

Start checks: rclpy ignores a parameter-file key that no node declared (a typo
such as ``force_limt_n``) and a file whose node key matches no node. Once the
nodes of a process are built, :func:`run_nodes` refuses both
(:func:`check_overrides`) and fixes ``use_sim_time`` (:func:`freeze`): one
line ``error: <file>: <node>: <what>`` and exit status 1, as for a missing
file, bad YAML or a value of the wrong type. ``node._parameter_overrides`` (the
values rclpy got from ``--params-file`` and ``-p``) is a private attribute of
rclpy 7.1.6; tests/test_param_files.py fails if a later rclpy drops it.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import math
import os
import re
import struct
import sys
import tempfile
import time
import traceback
import weakref
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from ear_force_common.interfaces import DIAGNOSTICS_TOPIC, QosSpec, Topic
from ear_force_common.params import ParamError, Schema, find_config, read_param_file
from ear_force_common.realtime import (
    IO_SWITCH_INTERVAL_S,
    LOOP_PRIORITY,
    REALTIME_SCHEMA,
    RealtimeSettings,
    leave_fifo,
    realtime_schema,
)
from ear_force_common.realtime import apply as realtime_apply

EXECUTORS = ('events', 'single')


def qos(spec: QosSpec | Topic, reader: bool = False, min_depth: int = 0, sim_time: bool = False) -> QoSProfile:
    """The rclpy QoS profile of a topic (or of a :class:`QosSpec`); ``reader``: a subscription's, with the topic's
    :attr:`~ear_force_common.interfaces.Topic.reader_depth` where it has one; ``min_depth``: a history at least
    that deep (the recorder's readers, :data:`~ear_force_common.interfaces.RECORDER_READER_DEPTH`); ``sim_time``: a
    writer's on sim time (lockstep), with :meth:`~ear_force_common.interfaces.Topic.writer_depth`."""
    depth = None
    if isinstance(spec, Topic):
        depth = spec.reader_depth if reader else (spec.writer_depth(sim_time) if sim_time else None)
        spec = spec.qos
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(depth or spec.depth, min_depth),
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable' else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE),
    )


FLUSH_S = 3.0
"""How long a stopping node waits for its stream readers to acknowledge what it sent (:func:`flush`), in all."""


def flush(node: Node, publishers: Iterable[Any], timeout_s: float = FLUSH_S) -> list[str]:
    """Before a writer goes: wait until every reliable reader has acknowledged what ``publishers`` sent
    (``Publisher.wait_for_all_acked``), at most ``timeout_s`` in all; returns the topics still not acknowledged, with
    one warning naming them. A node that ends while a reader is behind (a recorder that got no CPU for a while,
    lockstep's 30 s histories) takes the samples that reader has not yet been sent with it: bags of 7-24 of about
    2100-2300 force samples so, 2026-12-25. With config/fastdds/discovery.xml's 0.1 s heartbeat a reader that keeps up
    acknowledges within one period; None entries are skipped."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    behind = []
    for pub in publishers:
        if pub is None:
            continue
        try:
            ok = pub.wait_for_all_acked(Duration(nanoseconds=max(int((deadline - time.monotonic()) * 1e9), 0)))
        except Exception:  # noqa: BLE001 - a publisher already destroyed, a context gone: nothing to wait for
            ok = True
        if not ok:
            behind.append(pub.topic_name)
    if behind:
        node.get_logger().warning(f'stopping with {", ".join(behind)} not acknowledged by every reader within '
                                  f'{timeout_s:g} s: a reader behind may lack the last samples')
    return behind


def publisher_count(node: Node, resolved_name: str) -> int:
    """``node.count_publishers(resolved_name)`` for a name already resolved (``node.resolve_topic_name``) at a
    quarter of the cost: rclpy expands and validates the name on every call (17-21 us against 4.7-4.9 us on
    2026-12-24), and the safety layer counts the publishers of its topic on every sample (py-spy: 15 % of the
    supervisor's samples were in count_publishers, a third of that in the name's expansion)."""
    with node.handle:
        return node.handle.get_count_publishers(resolved_name)


def message_class(type_name: str) -> Any:
    """'sensor_msgs/msg/JointState' -> the Python message class."""
    import importlib

    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


_UNDECODABLE: weakref.WeakKeyDictionary[Node, dict[str, int]] = weakref.WeakKeyDictionary()


def undecodable(node: Node) -> dict[str, int]:
    """The messages :func:`subscribe` dropped for ``node`` because they do not decode, per topic name (live)."""
    return _UNDECODABLE.setdefault(node, {})


def subscribe(node: Node, topic: Topic, callback: Callable[..., Any], profile: QoSProfile) -> Any:
    """``node.create_subscription`` for ``topic``; a 1 kHz stream type (:data:`ear_force_common.cdr.DECODERS`) is
    taken raw and decoded by :mod:`ear_force_common.cdr`, a quarter less CPU per message than rclpy's typed take
    (docs/benchmarks.md, "The 1 kHz streams decoded from their bytes").

    Bytes that module does not read (another CDR encapsulation) go to rclpy's own deserializer; bytes neither
    reads are dropped, counted in :func:`undecodable` and logged (at most once a second), never raised: a
    malformed message must not end the node. ``callback(msg)``, or ``callback(msg, info)`` if it cannot be called
    with the message alone (rclpy's rule; the info as rclpy passes it).
    """
    import inspect

    from rclpy.serialization import deserialize_message

    from ear_force_common.cdr import DECODERS, CdrError

    msg_class = message_class(topic.type)
    decode = DECODERS.get(topic.type)
    if decode is None:
        return node.create_subscription(msg_class, topic.name, callback, profile)
    dropped = undecodable(node)

    def deliver(buf: bytes, *info: Any) -> None:
        try:
            msg = decode(buf)
        except CdrError as first:
            try:
                msg = deserialize_message(buf, msg_class)
            except Exception as exc:  # noqa: BLE001 - whatever rclpy raises on bytes it cannot read
                dropped[topic.name] = dropped.get(topic.name, 0) + 1
                node.get_logger().warning(f'{topic.name}: a message that does not decode was dropped ({first}; '
                                          f'rclpy: {exc})', throttle_duration_sec=1.0)
                return
        callback(msg, *info)

    try:                                          # rclpy's own rule (Subscription.callback): one argument if it can
        inspect.signature(callback).bind(object())
        on_raw: Callable[..., None] = deliver      # rclpy binds one argument first, so the info stays empty
    except TypeError:
        def on_raw(buf: bytes, info: Any) -> None:
            deliver(buf, info)
    return node.create_subscription(msg_class, topic.name, on_raw, profile, raw=True)


class TopicPublishers:
    """The publishers of one topic as ``node`` sees them, its name resolved once (namespace, remaps).

    The safety layer asks on every sample (:meth:`count`, :func:`publisher_count`) and reads the names on a
    change (:meth:`info`, the lookup of :class:`ear_force_safety.command_gate.PublisherWatch`)."""

    def __init__(self, node: Node, name: str) -> None:
        self.node = node
        self.name = node.resolve_topic_name(name)

    def count(self) -> int:
        """How many publishers the topic has now."""
        return publisher_count(self.node, self.name)

    def info(self) -> list:
        """rclpy's ``TopicEndpointInfo`` of each publisher (node name and namespace, QoS)."""
        return self.node.get_publishers_info_by_topic(self.name)


def stamp_ns(stamp: Time) -> int:
    """A message stamp as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def cdr_stamp_ns(data: bytes | memoryview) -> int | None:
    """The leading stamp [ns] of a serialized message whose first field is a ``builtin_interfaces/Time`` (a
    ``std_msgs/Header``'s stamp, a ``rosgraph_msgs/Clock``), read from its CDR bytes without decoding the rest;
    None if the bytes are too short.

    CDR: a 4-byte encapsulation header (its second byte odd: little endian), then ``int32 sec``, ``uint32 nanosec``.
    """
    if len(data) < 12:
        return None
    sec, nsec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * 1_000_000_000 + nsec


def starts_with_stamp(type_name: str) -> bool:
    """Whether messages of ``type_name`` ('pkg/msg/Type') start with a stamp (:func:`cdr_stamp_ns` reads it)."""
    if type_name == 'rosgraph_msgs/msg/Clock':
        return True
    fields = message_class(type_name).get_fields_and_field_types()
    return next(iter(fields.values()), '') == 'std_msgs/Header'


def to_stamp(ns: int) -> Time:
    """Integer nanoseconds as a message stamp."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# -- parameters ------------------------------------------------------------------------------------

def declare_schema(node: Node, schema: Schema, prefix: str = '', *, read_only: bool = True) -> None:
    """Declare every parameter of ``schema`` on ``node`` under ``prefix`` with a descriptor.

    The descriptor carries the description, unit and allowed range as text, and
    (with ``read_only``) marks parameters the schema says may not change while
    the loop runs. Range checks are done by the node's set-parameters callback
    with the schema's own messages (:func:`check_parameters`), so the reason
    names the value and the allowed interval.
    """
    for spec in schema.specs:
        desc = ParameterDescriptor(
            description=f'{spec.description} [{spec.unit}]',
            additional_constraints=f'allowed: {spec.range_text()}',
            read_only=read_only and not spec.live,
            # A parameter file may write 380 for 380.0: accept ints for float parameters.
            dynamic_typing=isinstance(spec.default, float),
        )
        node.declare_parameter(prefix + spec.name, spec.default, desc)


def read_schema(node: Node, schema: Schema, prefix: str = '') -> dict[str, Any]:
    """The node's current values of ``schema``'s parameters, checked (raises ParamError)."""
    values = {spec.name: node.get_parameter(prefix + spec.name).value for spec in schema.specs}
    try:
        return schema.resolve(values)
    except ParamError as exc:
        if not prefix or exc.name is None:
            raise
        text = str(exc)
        text = prefix + text if text.startswith(exc.name) else text
        raise ParamError(text, name=prefix + exc.name) from None


def check_parameters(params: Sequence[Any], schemas: dict[str, Schema]) -> SetParametersResult:
    """Check ``rclpy.Parameter`` changes against the schemas owning their prefixes.

    ``schemas`` maps a prefix ('' for none, 'aitsmfc.' ...) to a schema. A name no
    schema owns is left alone (rclpy has already checked that it was declared).
    """
    for p in params:
        for prefix, schema in schemas.items():
            if p.name.startswith(prefix) and p.name[len(prefix):] in schema:
                try:
                    schema[p.name[len(prefix):]].check(p.value)
                except ParamError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
    return SetParametersResult(successful=True)


# -- parameter overrides from the command line, checked at start ---------------------------------------

FIXED_AT_START = ('use_sim_time',)
"""Parameters no node may change once it runs: its clock (and every timer on it, the watchdogs) is built on them."""

_VALUE_FLAGS = frozenset({'-r', '--remap', '--log-level', '--log-config-file', '-e', '--enclave',
                          '--log-file-name'})
"""rcl's ROS arguments that take a value (skipped when looking for --params-file and -p)."""

_TYPE_TEXT = {'BOOL': 'true or false', 'INTEGER': 'a whole number', 'DOUBLE': 'a number', 'STRING': 'a string',
              'BYTE_ARRAY': 'a list of bytes', 'BOOL_ARRAY': 'a list of true/false',
              'INTEGER_ARRAY': 'a list of whole numbers', 'DOUBLE_ARRAY': 'a list of numbers',
              'STRING_ARRAY': 'a list of strings'}


@dataclass(frozen=True)
class Override:
    """One parameter value given to the process: a key of a ``--params-file`` section or a ``-p`` rule.

    Args:
        origin: the parameter file as given on the command line, or ``-p name:=value``.
        section: the node key as written in the file (``safety_supervisor``, ``/**``); for a ``-p``
            rule its node name, or ``''`` (every node).
        pattern: the node pattern rcl matches (``/safety_supervisor``, ``/**``).
        name, value: the parameter and its value.
    """

    origin: str
    section: str
    pattern: str
    name: str
    value: Any

    def applies_to(self, node_fqn: str) -> bool:
        """Whether rcl gives this value to the node ``node_fqn``."""
        from ear_force_common.params import section_matches

        return section_matches(self.pattern, node_fqn)

    def where(self, node: str) -> str:
        """``origin: section`` for a message, naming ``node`` when the section is a wildcard."""
        section = self.section or node
        label = section if section.strip('/').split('/')[-1] == node else f'{section} ({node})'
        return f'{self.origin}: {label}'


def ros_arguments(args: Sequence[str] | None = None) -> list[tuple[str, str]]:
    """The ``--params-file`` and ``-p``/``--param`` arguments among the ROS arguments of ``args``.

    ``args`` is what ``rclpy.init`` gets (``sys.argv`` if None): ROS arguments follow ``--ros-args``
    up to ``--`` or the end, as ``rclpy.utilities.remove_ros_args`` splits them.

    Returns:
        (flag, value) pairs in command-line order, flag ``--params-file`` or ``-p``.
    """
    argv = list(sys.argv if args is None else args)
    out: list[tuple[str, str]] = []
    inside = False
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == '--ros-args':
            inside = True
        elif a == '--':
            inside = False
        elif inside and i + 1 < len(argv) and a in ('--params-file', '-p', '--param'):
            out.append(('--params-file' if a == '--params-file' else '-p', argv[i + 1]))
            i += 1
        elif inside and a in _VALUE_FLAGS:
            i += 1
        i += 1
    return out


def command_line_overrides(args: Sequence[str] | None = None) -> list[Override]:
    """Every parameter value the ROS arguments of ``args`` give, in the order rcl applies them (later wins).

    Raises:
        ParamError: a parameter file that cannot be read (one line naming it).
    """
    import yaml

    out: list[Override] = []
    for flag, value in ros_arguments(args):
        if flag == '--params-file':
            for sec in read_param_file(value):
                out += [Override(value, sec.name, sec.pattern, k, v) for k, v in sec.params.items()]
            continue
        rule, _, text = value.partition(':=')
        node, _, name = rule.rpartition(':')
        try:
            parsed = yaml.safe_load(text)
        except yaml.YAMLError:
            parsed = text
        out.append(Override(f'-p {value}', node, '/' + node if node else '/**', name, parsed))
    return out


def _suggest(name: str, names: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``names``, or ''."""
    last = name.rsplit('.', 1)[-1]
    by_suffix = [n for n in names if n.endswith('.' + name) or n.rsplit('.', 1)[-1] == last]
    close = by_suffix[:1] or difflib.get_close_matches(name, names, n=1)
    if not close:
        leaves = {n.rsplit('.', 1)[-1]: n for n in names}
        close = [leaves[m] for m in difflib.get_close_matches(last, list(leaves), n=1)]
    return f' (did you mean {close[0]!r}?)' if close else ''


def _declared(node: Node) -> list[str]:
    return list(node.list_parameters([], 0).names)


def check_overrides(nodes: Node | Sequence[Node], args: Sequence[str] | None = None) -> None:
    """Refuse parameter values that no node of the process would use (rclpy ignores them silently).

    Run it once the nodes are built (whatever they declared by then counts). Two checks:

    - every ``--params-file`` has a section (its own name, a wildcard such as ``/**``) for at
      least one of ``nodes`` (else its node key is misspelt, or it is another node's file);
    - every parameter override a node received (``--params-file``, ``-p``, ``parameter_overrides``)
      names a parameter the node declared.

    Args:
        nodes: the nodes of this process.
        args: what ``rclpy.init`` got (``sys.argv`` if None), to name the file a value came from.

    Raises:
        ParamError: one line naming the file (or ``-p`` rule), the node and the key, with the closest
            known name if there is one, e.g. ``config/safety.yaml: safety_supervisor: unknown
            parameter 'force_limt_n' (did you mean 'force_limit_n'?)``.
    """
    nodes = [nodes] if isinstance(nodes, Node) else list(nodes)
    names = [n.get_name() for n in nodes]
    fqns = [n.get_fully_qualified_name() for n in nodes]
    for flag, path in ros_arguments(args):
        if flag != '--params-file':
            continue
        sections = read_param_file(path)
        if any(sec.matches(fqn) for sec in sections for fqn in fqns):
            continue
        if not sections:
            raise ParamError(f'{path}: no parameters for {", ".join(names)}: the file has no node sections '
                             f'(expected "{names[0]}: ros__parameters: name: value")')
        keys = ', '.join(repr(sec.name) for sec in sections)
        hint = next((_suggest(sec.name.strip('/').split('/')[-1], names) for sec in sections
                     if _suggest(sec.name.strip('/').split('/')[-1], names)), '')
        raise ParamError(f'{path}: no section for node {", ".join(names)}; the file has {keys}{hint}')
    given = command_line_overrides(args)
    for node, fqn in zip(nodes, fqns, strict=True):
        declared = _declared(node)
        for name in getattr(node, '_parameter_overrides', {}):
            if node.has_parameter(name):
                continue
            origin = [o for o in given if o.name == name and o.applies_to(fqn)]
            where = origin[-1].where(node.get_name()) if origin else f'parameter_overrides: {node.get_name()}'
            raise ParamError(f'{where}: unknown parameter {name!r}{_suggest(name, declared)}')


def freeze(node: Node, names: Iterable[str] = FIXED_AT_START) -> None:
    """Refuse every runtime change of ``names`` on ``node``: their values at this call stand, with a reason.

    ``use_sim_time`` is the reason this exists: flipped at runtime, rclpy switches the node clock,
    and a timer on it (the supervisor's watchdogs) stops until a /clock arrives that may never come.
    The callback is installed last, so rclpy runs it first: the TimeSource never sees a refused value.
    """
    fixed = {n: node.get_parameter(n).value for n in names if node.has_parameter(n)}

    def refuse(params: list[Any]) -> SetParametersResult:
        for p in params:
            if p.name in fixed and (type(p.value) is not type(fixed[p.name]) or p.value != fixed[p.name]):
                return SetParametersResult(
                    successful=False,
                    reason=f'{p.name} is fixed at start ({fixed[p.name]!r}): the node clock and its timers (the '
                           f'watchdogs) are built on it; restart the node with -p {p.name}:=... to change it')
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(refuse)


def start_checks(nodes: Node | Sequence[Node], args: Sequence[str] | None = None) -> None:
    """What :func:`run_nodes` does to every node once built: :func:`check_overrides`, then :func:`freeze`.

    A test or a process that builds its nodes itself calls this before spinning them.

    Raises:
        ParamError: see :func:`check_overrides`.
    """
    nodes = [nodes] if isinstance(nodes, Node) else list(nodes)
    check_overrides(nodes, args)
    for node in nodes:
        freeze(node)


def _node_in_traceback(exc: BaseException) -> Node | None:
    """The node whose construction raised ``exc`` (the ``self`` of a frame in its traceback), if any."""
    tb = exc.__traceback__
    found = None
    while tb is not None:
        candidate = tb.tb_frame.f_locals.get('self')
        if isinstance(candidate, Node):
            found = candidate
        tb = tb.tb_next
    return found


def describe_start_error(exc: BaseException, args: Sequence[str] | None = None) -> str:
    """One line for an error raised while a node was built, naming the file, node and key it came from.

    Handles the :class:`ParamError` of a schema check (its ``name``), rclpy's
    ``InvalidParameterTypeException`` (a value of the wrong type for a statically typed parameter)
    and ``InvalidParameterValueException``; anything else is its message on one line.
    """
    node = _node_in_traceback(exc)
    node_name = fqn = None
    if node is not None:
        with contextlib.suppress(Exception):      # a node that failed half-way may have no rcl handle
            node_name, fqn = node.get_name(), node.get_fully_qualified_name()
    text = ' '.join(str(exc).split())
    name = getattr(exc, 'name', None)
    value: Any = None
    wrong_type = ''
    if isinstance(exc, InvalidParameterTypeException):
        m = re.match(r"Trying to set parameter '([^']*)' to '(.*)' of type '(\w+)', expecting type '(?:Type\.)?(\w+)'",
                     text)
        if m:
            name, value = m.group(1), m.group(2)
            expected = _TYPE_TEXT.get(m.group(4), m.group(4).lower())
            wrong_type = f'has the wrong type ({m.group(3).lower()}); it must be {expected}'
    elif isinstance(exc, InvalidParameterValueException):
        name = text.rsplit(': ', 1)[-1]
        text = f'{name}: {text.rsplit(": ", 1)[0]}'
    try:
        given = command_line_overrides(args)
    except ParamError:
        given = []
    if not name and node_name:
        # A node's own check ("force_controller: sync = 'x' is unknown ..."): the key is the name before ' = '.
        text = text.removeprefix(f'{node_name}: ')
        m = re.match(r'([\w.]+) = ', text)
        name = m.group(1) if m and any(o.name == m.group(1) for o in given) else None
        if not name:
            return f'{node_name}: {text}'
    if not name:
        return text
    origin = [o for o in given if o.name == name and (fqn is None or o.applies_to(fqn))]
    if origin:
        value = origin[-1].value
    if wrong_type:
        text = f'{name} = {value!r} {wrong_type}'
    if origin:
        return f'{origin[-1].where(node_name or origin[-1].section or "?")}: {text}'
    return f'{node_name}: {text}' if node_name else text


def _init_error(exc: Exception) -> str:
    """One line for an rcl error at ``rclpy.init`` (a parameter file rcl cannot parse, a bad -p rule)."""
    text = ' '.join(str(exc).split()).removeprefix('failed to initialize rcl: ')
    detail = re.sub(r', at /\S+:\d+', '', text.split('Error: ', 1)[-1])
    m = re.search(r"params file: '--params-file (.+?)'", text)
    if m:
        return f'{m.group(1)}: not a ROS 2 parameter file ({detail})'
    m = re.search(r"override rule: '(.+?)'", text)
    if m:
        return f'{m.group(1)}: cannot parse the parameter rule (expected -p name:=value; {detail})'
    return f'cannot start: {re.sub(r", at /[^,]+", "", text)}'


DISCOVERY_PROFILE = 'fastdds/discovery.xml'
"""config/fastdds/discovery.xml: the Fast DDS participant profile of every process of the graph (its comment says
what it changes and why)."""
PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
"""Where Fast DDS 2.x (Jazzy) and 3.x look for an XML profile file."""


def use_discovery_profile() -> str | None:
    """Point Fast DDS at config/fastdds/discovery.xml, before this process creates its first participant.

    Only for rmw_fastrtps_cpp (RMW_IMPLEMENTATION unset or that), and only if no profile file is set already (a
    lab's own wins; its children inherit the choice through the environment). Returns the file it set, or None.
    A missing file costs only discovery time: one warning on stderr, and the process goes on.
    """
    if os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        return None
    if any(os.environ.get(v) for v in PROFILE_VARS):
        return None
    try:
        path = str(find_config(DISCOVERY_PROFILE))
    except ParamError as exc:
        print(f'warning: Fast DDS keeps its default discovery (slower start-up): {exc}', file=sys.stderr)
        return None
    os.environ[PROFILE_VARS[0]] = path
    return path


def init_checked(args: Sequence[str] | None = None) -> str:
    """``rclpy.init(args)``, with its parameter files read first; '' or a one-line reason it failed.

    A missing file, bad YAML or a file that is not a parameter file is found here, by reading each
    ``--params-file`` (rcl's own messages name neither line nor key well); what only rcl refuses
    (mixed-type lists ...) is its error on one line. rcl's own error log during init is muted: the
    returned line says it all.
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.logging import LoggingSeverity, get_logger_level, set_logger_level

    argv = list(sys.argv if args is None else args)
    for flag, path in ros_arguments(argv):
        if flag == '--params-file':
            try:
                read_param_file(path)
            except ParamError as exc:
                return str(exc)
    use_discovery_profile()
    muted = not any('rcl' in a for flag, a in zip(argv, argv[1:], strict=False) if flag == '--log-level')
    level = get_logger_level('rcl')
    if muted:
        set_logger_level('rcl', LoggingSeverity.FATAL)
    try:
        rclpy.init(args=argv)
    except _rclpy.RCLError as exc:
        return _init_error(exc)
    finally:
        if muted:
            set_logger_level('rcl', level)
    return ''


class _Held:
    discard = False


@contextlib.contextmanager
def _held_output() -> Iterator[_Held]:
    """Hold what the process writes to stdout/stderr (rcl logs too) until the block ends.

    At the end it is written out, unless the block set ``discard``: a node that fails its start
    checks then prints one line, not its start-up log for a configuration that never runs. Any
    other failure (a device that does not answer) keeps its log: that is where the cause is.
    """
    held = _Held()
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:
        yield held                      # no stdout/stderr to hold
        return
    files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    os.dup2(files[0].fileno(), 1)
    os.dup2(files[1].fileno(), 2)
    try:
        yield held
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, copy, f in zip((1, 2), saved, files, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
            if not held.discard:
                f.seek(0)
                data = f.read()
                if data:
                    os.write(fd, data)
            f.close()


# -- diagnostics -----------------------------------------------------------------------------------

def diagnostic_status(name: str, hardware_id: str, level: bytes, message: str,
                      values: dict[str, Any]) -> DiagnosticStatus:
    """One DiagnosticStatus with the values as text (floats to 6 significant digits)."""
    return DiagnosticStatus(
        level=level, name=name, message=message, hardware_id=hardware_id,
        values=[KeyValue(key=k, value=(f'{v:.6g}' if isinstance(v, float) else str(v))) for k, v in values.items()])


def diagnostic_array(*statuses: DiagnosticStatus) -> DiagnosticArray:
    """A DiagnosticArray holding ``statuses`` (its field is ``status``: rosidl ignores a misspelt keyword)."""
    msg = DiagnosticArray(status=list(statuses))
    if len(msg.status) != len(statuses):
        raise AssertionError('DiagnosticArray lost its statuses')
    return msg


class Diagnostics:
    """Publishes one DiagnosticStatus per second on /diagnostics for a node.

    Call :meth:`publish` from the node's 1 Hz timer with the level and key values.
    """

    def __init__(self, node: Node, hardware_id: str = 'simulation') -> None:
        self.node = node
        self.hardware_id = hardware_id
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC.name, qos(DIAGNOSTICS_TOPIC))

    def publish(self, level: bytes, message: str, values: dict[str, Any]) -> None:
        """Publish one status (level: DiagnosticStatus.OK / WARN / ERROR); the messages :func:`subscribe` dropped
        undecoded are added as ``undecodable <topic>`` (only once there are some)."""
        dropped = _UNDECODABLE.get(self.node)
        if dropped:
            values = {**values, **{f'undecodable {topic}': n for topic, n in dropped.items()}}
        msg = diagnostic_array(diagnostic_status(self.node.get_fully_qualified_name(), self.hardware_id, level,
                                                 message, values))
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)


class Throttled:
    """Log a recurring message at most once per ``period_s``, cheaply.

    rclpy's own ``throttle_duration_sec`` inspects the caller's frame on every call (measured: 250 us a
    call with rclpy 7.1.6), so a node refusing a 1 kHz stream through it fell behind its queues and never
    caught up. Here the check is a clock read; ``text`` may be a callable, formatted only when logged;
    the messages suppressed meanwhile are counted in the next line.
    """

    def __init__(self, node: Node, period_s: float = 1.0) -> None:
        self.logger = node.get_logger()
        self.period_s = period_s
        self._next: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def log(self, level: str, key: str, text: str | Callable[[], str]) -> None:
        """``level`` is 'warning' or 'error'; ``key`` names the message for its period."""
        now = time.monotonic()
        if now < self._next.get(key, 0.0):
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._next[key] = now + self.period_s
        n = self._suppressed.pop(key, 0)
        line = text() if callable(text) else text
        line += f' (and {n} more in the last {self.period_s:g} s)' if n else ''
        # One call site per severity: rclpy refuses a call site whose severity changes between calls.
        if level == 'error':
            self.logger.error(line)
        else:
            self.logger.warning(line)


class RateMeter:
    """Counts events in wall time: achieved rate and deadline misses since the last report."""

    def __init__(self, period_s: float, miss_factor: float = 1.5) -> None:
        self.period_s = period_s
        self.limit_s = miss_factor * period_s
        self.last: float | None = None
        self.count = 0
        self.misses = 0
        self.total_misses = 0
        self.window_start = time.perf_counter()

    def tick(self) -> float:
        """Record one event; returns the wall time since the previous one (NaN for the first)."""
        now = time.perf_counter()
        gap = math.nan if self.last is None else now - self.last
        if gap > self.limit_s:
            self.misses += 1
            self.total_misses += 1
        self.last = now
        self.count += 1
        return gap

    def report(self) -> tuple[float, int]:
        """(rate in Hz, misses) since the previous report; starts a new window."""
        now = time.perf_counter()
        rate = self.count / max(now - self.window_start, 1e-9)
        misses = self.misses
        self.count, self.misses, self.window_start = 0, 0, now
        return rate, misses


# -- spinning --------------------------------------------------------------------------------------

class NodeFailure:
    """Shared record of callback failures; ends the spin loop when set."""

    def __init__(self) -> None:
        self.failed = False
        self.future: Future | None = None

    def fail(self, node: Node, where: str, exc: BaseException) -> None:
        node.get_logger().error(f'{where} failed: {exc!r}\n{traceback.format_exc()}')
        self._end()

    def end(self, message: str) -> None:
        """End the spin with a failure and one line, ``error: <message>`` (run_nodes' form for a start that failed,
        which the launcher reports): for a start-up step that runs in the executor, no traceback."""
        print(f'error: {message}', flush=True)
        self._end()

    def _end(self) -> None:
        self.failed = True
        if self.future is not None and not self.future.done():
            self.future.set_result(False)


FAILURE = NodeFailure()
"""One per process: any guarded callback that raises ends the process's spin with a failure."""


def guarded(node: Node, fn: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a callback: an exception is logged and ends the spin loop (never reaches the executor)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except KeyboardInterrupt:
            return None          # a stop request: spin() sees STOP within 0.2 s
        except Exception as exc:  # noqa: BLE001 - a node must not die inside the executor
            if STOP['requested'] or not node.context.ok():
                return None      # the context went down under this callback (shutdown): not a failure
            FAILURE.fail(node, getattr(fn, '__qualname__', repr(fn)), exc)
            return None

    return wrapper


class Spinning:
    """Whether an executor runs ``node`` yet: set by the node's first timer callback (the timer is then cancelled).

    A node that publishes from its own I/O thread (force_sensor's reader, usm_driver's loop) starts that thread at
    construction (autostart). In a composed process (``ear_force_bringup.compose``) the process's other nodes are
    built, checked and given their real-time settings after it, and only then does the one executor spin: what the
    thread published meanwhile waits in the queues of the process's own readers (the supervisor, the controller) and
    reaches them up to 0.3 s late, a burst that the supervisor rightly trips ``sample_late`` on. Seen on the fake NI
    rig, composed (2026-12-24): 4 of 5 runs tripped at start-up that way, the first 90 ms after the spin began, with
    force samples 300 ms old in the queue. Such a node publishes only once ``started``; ``on_start`` runs (in the
    executor, guarded: an exception ends the process's spin with a failure) right before it is set.
    """

    PERIOD_S = 0.001

    def __init__(self, node: Node, on_start: Callable[[], None] | None = None) -> None:
        self.started = False
        self._on_start = on_start
        self._timer = node.create_timer(self.PERIOD_S, guarded(node, self._first))

    def _first(self) -> None:
        self._timer.cancel()
        if not self.started and self._on_start is not None:
            self._on_start()
        self.started = True


def make_executor(kind: str) -> Executor:
    """'events' (rclpy.experimental.EventsExecutor) or 'single' (SingleThreadedExecutor)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == 'single':
        return SingleThreadedExecutor()
    raise ValueError(f'executor = {kind!r} is unknown; allowed: {", ".join(EXECUTORS)}')


def spin(nodes: Iterable[Node], executor_kind: str = 'events', done: Future | None = None) -> bool:
    """Spin ``nodes`` on one executor until shutdown (SIGINT/SIGTERM), a failure, or ``done``.

    Returns:
        True on a clean end, False if a callback failed.
    """
    executor = make_executor(executor_kind)
    nodes = list(nodes)
    for node in nodes:
        executor.add_node(node)
    future = done if done is not None else Future()
    FAILURE.future = future
    try:
        while rclpy.ok() and not future.done() and not FAILURE.failed and not STOP['requested']:
            executor.spin_until_future_complete(future, timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass                     # SIGINT/SIGTERM: rclpy has shut the context down; a clean end
    except Exception as exc:  # noqa: BLE001
        if nodes and not STOP['requested'] and rclpy.ok():
            FAILURE.fail(nodes[0], 'executor', exc)
    finally:
        for node in nodes:
            try:
                executor.remove_node(node)
            except Exception:  # noqa: BLE001 - the context may already be shut down
                pass
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
    return not FAILURE.failed


STOP = {'requested': False}
"""Set by SIGINT/SIGTERM: from then on an exception out of the executor is part of shutting down."""


def _stop_requested(signum: int, frame: Any) -> None:
    STOP['requested'] = True
    # Complete the future the executor spins on: a busy executor (a composed lockstep graph
    # never idles) returns only when its future is done, not on its timeout.
    future = FAILURE.future
    if future is not None and not future.done():
        future.set_result(None)


def handle_sigterm() -> None:
    """Make SIGINT and SIGTERM end the process cleanly.

    rclpy's own handlers shut the context down under the running executor, and the
    EventsExecutor of rclpy 7.1.6 then keeps spinning inside C++ forever (measured: a
    node at 38 % CPU after SIGTERM). Raising KeyboardInterrupt from a handler instead
    was seen to wedge it too, once in about 50 runs, when the interrupt landed inside
    the executor's C++ -> Python call (the node then needed SIGKILL). So the handlers
    only set a flag and complete the future :func:`spin` waits on: a busy executor (a
    composed lockstep graph never idles) returns on that, not on its 0.2 s timeout.
    Every spin loop stops when it sees the flag; then the nodes are destroyed and the
    context is shut down in order.
    :func:`spin` treats any error after a stop request as clean.
    """
    import signal

    signal.signal(signal.SIGTERM, _stop_requested)
    signal.signal(signal.SIGINT, _stop_requested)


class BackgroundExecutor:
    """An executor that spins in its own thread, so that the main thread's waits end on time and on Ctrl-C.

    rclpy 7.1.6's EventsExecutor looks at the future it spins on, and at its timeout, only once its
    event queue is empty. Measured (3 streams flooding a 0.5 ms callback): a future completed from a
    callback was seen 0.8-5 s later, after the whole backlog. An observer that falls behind 1 kHz
    streams (the launcher's monitor on a loaded 2-core machine) then never returned from a 0.05 s
    spin and never looked at its Ctrl-C flag: a CI run's launcher needed 46 s to begin stopping the
    graph after SIGINT. A timer on the node does not help, its event queues behind the backlog.

    So the executor spins here in a thread of its own (it inherits the creating thread's scheduling:
    start it after the real-time settings), and :meth:`spin_until_future_complete` only waits in the
    caller's thread: it returns within :data:`STOP_POLL_S` of the future being done, when its timeout
    has passed, or with KeyboardInterrupt within :data:`STOP_POLL_S` of SIGINT/SIGTERM
    (:func:`handle_sigterm`), whatever the executor's backlog. The node's callbacks run in the spin
    thread: what the main thread reads of them must be safe to read while they run (scalars, or
    containers it does not iterate meanwhile).
    Every other attribute is the wrapped executor's.
    """

    def __init__(self, executor: Executor) -> None:
        import threading

        self._executor = executor
        self._halt = Future()
        self._thread = threading.Thread(target=self._spin, name='executor', daemon=True)
        self.error: BaseException | None = None
        """An exception out of the executor's spin (which ends the spin thread), None while it runs."""

    def __getattr__(self, name: str) -> Any:
        return getattr(self._executor, name)

    def start(self) -> None:
        """Start spinning in the background."""
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._halt.done() and rclpy.ok():
                self._executor.spin_until_future_complete(self._halt, timeout_sec=0.1)
        except Exception as exc:  # noqa: BLE001 - the main thread sees it in .error and by running()
            if not self._halt.done() and not STOP['requested']:
                self.error = exc

    def running(self) -> bool:
        """True while the spin thread runs."""
        return self._thread.is_alive()

    def spin_until_future_complete(self, future: Future, timeout_sec: float | None = None) -> None:
        """Wait until ``future`` is done or ``timeout_sec`` passed (None: no limit).

        Raises:
            KeyboardInterrupt: a stop was requested (SIGINT/SIGTERM), before or during the wait; the caller's
                own wait loops (an operator action retried until its deadline, say) end with it.
        """
        deadline = None if timeout_sec is None else time.monotonic() + timeout_sec
        # Polled in slices of at most STOP_POLL_S: the SIGINT/SIGTERM handler only sets a flag, and a done
        # callback per call would pile up on the futures the launcher waits on again and again (its idle one).
        while not future.done():
            if STOP['requested']:
                raise KeyboardInterrupt   # out of every wait loop of the caller (a service call, an operator action)
            left = STOP_POLL_S if deadline is None else min(STOP_POLL_S, deadline - time.monotonic())
            if left <= 0:
                return
            time.sleep(left)

    def stop(self, timeout_s: float = 5.0) -> bool:
        """End the spin thread (it returns once the executor's queue is empty); True if it ended in time."""
        if not self._halt.done():
            self._halt.set_result(None)
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        return not self._thread.is_alive()


STOP_POLL_S = 0.02
"""How often a :meth:`BackgroundExecutor.spin_until_future_complete` looks at the stop flag [s]."""


def declare_realtime(node: Node, priority: int = LOOP_PRIORITY) -> None:
    """Declare the ``realtime.*`` parameters (:func:`~ear_force_common.realtime.realtime_schema`) on a node.

    ``priority``: the default SCHED_FIFO priority (the 1 kHz nodes 50, the recorder 20).
    """
    declare_schema(node, realtime_schema(priority))


def on_sim_time(node: Node) -> bool:
    """Whether ``node`` runs on lockstep's sim time: it reads ``/clock`` (``use_sim_time``), or it is the clock
    (membrane_sim in lockstep: ``mode: lockstep``, on the wall clock itself since it publishes ``/clock``)."""
    if node.get_parameter('use_sim_time').value:
        return True
    return node.has_parameter('mode') and node.get_parameter('mode').value == 'lockstep'


def apply_realtime(nodes: Sequence[Node], executor_kind: str = 'events') -> dict[str, Any]:
    """Apply the ``realtime.*`` settings of the real-time nodes among ``nodes`` to this process.

    Nodes on sim time (lockstep, :func:`on_sim_time`) and nodes without the parameters ask for nothing. Several
    nodes in one process (composed) get the strongest request of them. What was applied is kept on every
    node as ``node.realtime`` (for its /diagnostics) and logged once; a refusal is one warning.
    """
    want = RealtimeSettings()
    for node in nodes:
        if node.has_parameter(REALTIME_SCHEMA.names()[0]) and not on_sim_time(node):
            want = want.merge(RealtimeSettings.from_params(read_schema(node, REALTIME_SCHEMA)))
    if not want.any or not nodes:
        return {}
    logger = nodes[0].get_logger()
    if executor_kind != 'events' and want.priority > 0:
        # Measured: with the SingleThreadedExecutor at SCHED_FIFO the one-process-per-node graph did not come up
        # within 60 s (and a composed one with membrane_sim's thread clock tripped force_stale at once).
        logger.warning(f'realtime.priority {want.priority}: not applied with the {executor_kind} executor (at '
                       'SCHED_FIFO it starves the graph); time-shared')
        want = RealtimeSettings(0, want.lock_memory, want.cpu_affinity, want.freeze_gc)
    got = realtime_apply(want, logger.warning)
    for node in nodes:
        node.realtime = got
    logger.info('real time: ' + ', '.join(f'{k} {v}' for k, v in got.items()))
    applied = want.priority if got['sched'] != 'other' else 0
    for node in nodes:
        hook = getattr(node, 'realtime_applied', None)
        if callable(hook):
            hook(applied)                  # a driver puts its hardware I/O thread above the node (realtime.py)
    return got


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None,
              executor_kind: str | None = None) -> int:
    """``main()`` body: init, build the nodes, check them, spin, destroy, shut down; returns the exit status.

    The executor is ``executor_kind``, else ``$EAR_FORCE_EXECUTOR``, else ``events``. Once built,
    every node goes through :func:`start_checks` (no parameter value that no node declared, no
    parameter file without a section for these nodes; ``use_sim_time`` fixed). A parameter error
    at start (a bad file, an unknown key, a wrong type, a value out of range) is one line,
    ``error: <file>: <node>: <what>``, and exit status 1: no traceback, and none of the start-up
    log of a node that will not run.
    """
    executor_kind = executor_kind or os.environ.get('EAR_FORCE_EXECUTOR', 'events')
    argv = list(sys.argv if args is None else args)
    if any(getattr(f, 'HARDWARE_IO', False) for f in factories):
        # Before the nodes exist, time-shared too: with Python's 5 ms, the start-up (parameter checks, the real-time
        # settings, the executor) held usm_driver's daq loop off the GIL for over 10 ms right after activation in
        # 4 of 14 starts on the fake NI rig, and the board's 10 ms watchdog cut the output (1 in 28 with it).
        sys.setswitchinterval(IO_SWITCH_INTERVAL_S)
    why = init_checked(argv)
    if why:
        print(f'error: {why}', flush=True)
        return 1
    handle_sigterm()
    nodes: list[Node] = []
    ok = False
    applied: dict[str, Any] = {}
    try:
        with _held_output() as held:
            try:
                for factory in factories:
                    nodes.append(factory())
                start_checks(nodes, argv)
            except (ParamError, InvalidParameterTypeException, InvalidParameterValueException):
                held.discard = True      # a configuration that never runs: its start-up log would only mislead
                raise
        applied = apply_realtime(nodes, executor_kind)
        ok = spin(nodes, executor_kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        ok = not FAILURE.failed
    except (ParamError, ValueError, InvalidParameterTypeException, InvalidParameterValueException) as exc:
        print(f'error: {describe_start_error(exc, argv)}', flush=True)
        ok = False
    finally:
        if applied.get('sched', 'other') != 'other':
            leave_fifo()                 # the teardown time-shared (realtime.leave_fifo)
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0 if ok else 1
