"""The one /diagnostics status builder and the parameter tables of the nodes."""

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterType

from vibsep_ros.common import status
from vibsep_ros.common.runtime import ParameterSpec, _parameter_type, descriptor


def test_a_status_keeps_its_values_in_order_and_names_its_level():
    built = status.status('/vibsep/simulator', status.WARN, 'late', {'b': '2', 'a': '1'})
    assert (built.name, built.level, built.message, built.hardware_id) == (
        '/vibsep/simulator', DiagnosticStatus.WARN, 'late', status.HARDWARE_ID)
    assert [(kv.key, kv.value) for kv in built.values] == [('b', '2'), ('a', '1')]
    assert status.LEVEL_NAMES[built.level] == 'WARN'


def test_an_unknown_level_is_refused():
    with pytest.raises(ValueError, match=r'level: must be one of DiagnosticStatus OK, WARN, ERROR, STALE \(got 7\)'):
        status.status('x', 7, 'no such level')


@pytest.mark.parametrize('stamp_ns, sec, nanosec', [(None, 0, 0), (12_345_000_000_001, 12_345, 1)])
def test_an_array_is_stamped_with_simulation_time(stamp_ns, sec, nanosec):
    array = status.status_array([status.status('x', status.OK, 'fine')], stamp_ns)
    assert (array.header.stamp.sec, array.header.stamp.nanosec) == (sec, nanosec)
    assert [s.name for s in array.status] == ['x']


@pytest.mark.parametrize('default, expected', [
    (True, ParameterType.PARAMETER_BOOL), (3, ParameterType.PARAMETER_INTEGER),
    (0.5, ParameterType.PARAMETER_DOUBLE), ('/vibsep', ParameterType.PARAMETER_STRING),
    ([1.0, 2.0], ParameterType.PARAMETER_DOUBLE_ARRAY), (['corner_1'], ParameterType.PARAMETER_STRING_ARRAY),
])
def test_a_parameter_type_follows_its_default(default, expected):
    assert _parameter_type(ParameterSpec('p', default, 'd').default) == expected


@pytest.mark.parametrize('default', [[], None, {'a': 1}])
def test_a_default_without_a_type_is_refused(default):
    with pytest.raises(TypeError, match='default'):
        _parameter_type(default)


def test_a_descriptor_carries_range_constraints_and_read_only():
    built = descriptor('Fixed step, s.', ParameterType.PARAMETER_DOUBLE, floating=(1e-5, 1e-2),
                       constraints='a whole number of steps', read_only=True)
    assert (built.description, built.type, built.additional_constraints, built.read_only) == (
        'Fixed step, s.', ParameterType.PARAMETER_DOUBLE, 'a whole number of steps', True)
    assert [(r.from_value, r.to_value) for r in built.floating_point_range] == [(1e-5, 1e-2)]
    assert not descriptor('d', ParameterType.PARAMETER_BOOL).read_only
