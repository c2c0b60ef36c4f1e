"""ear_force_common: units, scalar/batch operations, parameter schemas and files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ear_force_common.ops import BATCH, SCALAR, ops_for
from ear_force_common.params import ParamError, ParamSpec, Schema, load_ros_params
from ear_force_common.units import m_from_mm, mm_from_m


def test_units_round_trip() -> None:
    assert mm_from_m(0.0006) == pytest.approx(0.6)
    assert m_from_mm(250.0) == pytest.approx(0.25)
    arr = np.array([1e-3, -2e-3])
    np.testing.assert_allclose(m_from_mm(mm_from_m(arr)), arr)


@pytest.mark.parametrize('x, rho, expected', [
    (0.02, 0.1, 0.02 ** 0.1), (-0.02, 0.1, -(0.02 ** 0.1)), (0.0, 0.1, 0.0), (4.0, 0.5, 2.0),
    (-8.0, 1 / 3, -2.0),
])
def test_sig_eq12(x: float, rho: float, expected: float) -> None:
    """sig(x)^rho = |x|^rho sign(x), eq. (12), the same on floats and on arrays."""
    assert SCALAR.sig(x, rho) == pytest.approx(expected, rel=1e-12, abs=0)
    assert BATCH.sig(np.array([x]), rho)[0] == pytest.approx(expected, rel=1e-12, abs=0)


@pytest.mark.parametrize('s, phi, expected', [(0.05, 0.02, 1.0), (-0.05, 0.02, -1.0), (0.01, 0.02, 0.5),
                                              (-0.005, 0.02, -0.25), (0.0, 0.02, 0.0), (0.02, 0.02, 1.0)])
def test_sat_eq46(s: float, phi: float, expected: float) -> None:
    """sat(s/phi), eq. (46): sign(s) outside the boundary layer, s/phi inside."""
    assert SCALAR.clip(s / phi, -1.0, 1.0) == pytest.approx(expected)
    assert BATCH.clip(np.array([s]) / phi, -1.0, 1.0)[0] == pytest.approx(expected)


def test_scalar_and_batch_ops_agree() -> None:
    xs = [-2.5, -1e-9, 0.0, 3e-7, 1.75]
    arr = np.array(xs)
    for name in ('exp', 'sin', 'cos', 'sign', 'floor'):
        np.testing.assert_allclose(getattr(BATCH, name)(arr), [getattr(SCALAR, name)(x) for x in xs],
                                   rtol=1e-15, err_msg=name)
    assert ops_for(None) is SCALAR and ops_for(4) is BATCH
    with pytest.raises(ValueError, match='batch'):
        ops_for(0)


def test_param_spec_ranges_and_messages() -> None:
    rho = ParamSpec('rho', 0.1, '-', 'exponent', lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    assert rho.check(0.5) == 0.5
    for bad in (0.0, 1.0, 1.2, -0.1, math.nan):
        with pytest.raises(ParamError, match='rho'):
            rho.check(bad)
    with pytest.raises(ParamError, match=r'outside \(0, 1\)'):
        rho.check(1.2)
    with pytest.raises(ParamError, match='must be a number'):
        rho.check('0.1')
    np.testing.assert_array_equal(rho.check([0.1, 0.2]), [0.1, 0.2])
    with pytest.raises(ParamError):
        rho.check([0.1, 2.0])
    law = ParamSpec('law', 'pi', '-', 'law', choices=('pi', 'aitsmfc'))
    with pytest.raises(ParamError, match="unknown; allowed"):
        law.check('pid')


def test_schema_resolve_rejects_unknown_names() -> None:
    schema = Schema('demo', (ParamSpec('a', 1.0, 'N', 'a'), ParamSpec('n', 2, '-', 'count', lo=1)))
    assert schema.resolve({'a': 3}) == {'a': 3.0, 'n': 2}
    with pytest.raises(ParamError, match="no parameter 'b'; known: a, n"):
        schema.resolve({'b': 1})
    assert schema.resolve({'b': 1}, strict=False) == {'a': 1.0, 'n': 2}
    with pytest.raises(ParamError, match='whole number'):
        schema.resolve({'n': 1.5})


def test_load_ros_params(tmp_path) -> None:
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    use_sim_time: true\n    g: {a: 1}\n'
                 'node:\n  ros__parameters:\n    g:\n      a: 2\n      b: 3.5\n')
    assert load_ros_params(f, 'node') == {'use_sim_time': True, 'g.a': 2, 'g.b': 3.5}
    assert load_ros_params(f, 'other') == {'use_sim_time': True, 'g.a': 1}
    bad = tmp_path / 'bad.yaml'
    bad.write_text('node: {x: 1}\n')
    with pytest.raises(ParamError, match='ros__parameters'):
        load_ros_params(bad, 'node')
    with pytest.raises(ParamError, match='cannot read'):
        load_ros_params(tmp_path / 'missing.yaml', 'node')
    junk = tmp_path / 'junk.yaml'
    junk.write_text('a: [unclosed\n')
    with pytest.raises(ParamError, match='not valid YAML'):
        load_ros_params(junk, 'node')


def test_diagnostics_arrays_carry_their_status() -> None:
    """DiagnosticArray's field is 'status': built with 'statuses=' it was silently empty on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from ear_force_ros.wiring import diagnostic_array, diagnostic_status

    st = diagnostic_status('/membrane_sim', 'simulation', DiagnosticStatus.WARN, 'deadline misses',
                           {'rate_hz': 999.51234567, 'misses': 3})
    msg = diagnostic_array(st)
    assert len(msg.status) == 1 and msg.status[0].message == 'deadline misses'
    assert [(kv.key, kv.value) for kv in msg.status[0].values] == [('rate_hz', '999.512'), ('misses', '3')]


@pytest.mark.ros
def test_publisher_count_agrees_with_count_publishers_in_a_namespace_and_remapped(monkeypatch) -> None:
    """ros.publisher_count (the safety layer's per-sample count, the name resolved once) counts what rclpy's
    count_publishers counts for the resolved name: none, one, two, and after one leaves."""
    import rclpy
    from graph_util import private_rclpy
    from std_msgs.msg import Bool

    from ear_force_common import interfaces as itf
    from ear_force_ros.wiring import publisher_count, qos

    with private_rclpy(monkeypatch) as (ctx, executor):
        node = rclpy.create_node('counter', namespace='rig1', context=ctx,
                                 cli_args=['--ros-args', '-r', 'safety/tripped:=/elsewhere/tripped'])
        resolved = node.resolve_topic_name(itf.SAFETY_TRIPPED.name)
        assert resolved == '/elsewhere/tripped'
        writers = []
        for n in range(3):
            assert publisher_count(node, resolved) == node.count_publishers(resolved) == n
            w = rclpy.create_node(f'writer{n}', context=ctx)
            writers.append((w, w.create_publisher(Bool, resolved, qos(itf.SAFETY_TRIPPED))))
        writers.pop()[0].destroy_node()
        assert publisher_count(node, resolved) == node.count_publishers(resolved) == 2
        assert publisher_count(node, '/rig1/safety/tripped') == 0
        for w, _ in writers:
            w.destroy_node()
        node.destroy_node()
