"""Parameter sets of every type on the simulator and motor nodes, through their
``set_parameters`` service as any ROS tool sends them: a wrong type or a bad value is refused
with a reason, the value stays, and the node keeps running.

Property-based (hypothesis), derandomized so that every run tries the same examples.
"""

import functools

import node_waits
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter

from vibsep_ros.nodes.motor import MotorNode
from vibsep_ros.nodes.simulator import SimulatorNode

NAMESPACE = '/garbage'
INT64 = st.integers(-(2 ** 63), 2 ** 63 - 1)
FLOATS = st.floats(allow_nan=True, allow_infinity=True)
spin_until = functools.partial(node_waits.spin_until, timeout=15.0)

# (type, field of ParameterValue, strategy of its content)
VALUES = [
    (ParameterType.PARAMETER_BOOL, 'bool_value', st.booleans()),
    (ParameterType.PARAMETER_INTEGER, 'integer_value', INT64),
    (ParameterType.PARAMETER_DOUBLE, 'double_value', FLOATS),
    (ParameterType.PARAMETER_STRING, 'string_value', st.text(max_size=20)),
    (ParameterType.PARAMETER_BYTE_ARRAY, 'byte_array_value',
     st.lists(st.binary(min_size=1, max_size=1), max_size=5)),
    (ParameterType.PARAMETER_BOOL_ARRAY, 'bool_array_value', st.lists(st.booleans(), max_size=5)),
    (ParameterType.PARAMETER_INTEGER_ARRAY, 'integer_array_value', st.lists(INT64, max_size=5)),
    (ParameterType.PARAMETER_DOUBLE_ARRAY, 'double_array_value', st.lists(FLOATS, max_size=5)),
    (ParameterType.PARAMETER_STRING_ARRAY, 'string_array_value',
     st.lists(st.text(max_size=8), max_size=5)),
]


@st.composite
def parameter_values(draw):
    kind, field, content = draw(st.sampled_from(VALUES))
    return ParameterValue(type=kind, **{field: draw(content)})


def _check_every_set_is_answered_and_kept_consistent(ros, make_node, examples,
                                                     wrong_type_only=False):
    context, executor, add = ros
    node = add(make_node(context))
    client_node = add(Node('garbage_client', namespace=NAMESPACE, context=context))
    client = client_node.create_client(SetParameters, f'{node.get_name()}/set_parameters')
    assert client.wait_for_service(timeout_sec=15.0)
    names = sorted(name for name in node._parameters if name != 'use_sim_time')
    declared = {name: node.get_parameter(name).type_ for name in names}

    @settings(max_examples=examples, derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(name=st.sampled_from(names), value=parameter_values())
    def check(name, value):
        if wrong_type_only and value.type == declared[name].value:
            return
        before = node.get_parameter(name).get_parameter_value()
        future = client.call_async(SetParameters.Request(
            parameters=[ParameterMsg(name=name, value=value)]))
        spin_until(executor, future.done, what=f'answer to {name}')
        result = future.result().results[0]
        after = node.get_parameter(name).get_parameter_value()
        if value.type != declared[name].value:
            assert not result.successful, (name, value)
        if result.successful:
            assert Parameter.from_parameter_msg(ParameterMsg(name=name, value=after)).value == \
                Parameter.from_parameter_msg(ParameterMsg(name=name, value=value)).value
        else:
            assert result.reason, (name, value)
            assert after == before, (name, value)

    check()
    return node, executor


def _fast_simulator(context):
    return SimulatorNode(context=context, namespace=NAMESPACE,
                         parameter_overrides=[Parameter('real_time_factor', value=0.0)])


def test_simulator_refuses_parameters_of_a_wrong_type_and_keeps_stepping(ros):
    node, executor = _check_every_set_is_answered_and_kept_consistent(
        ros, _fast_simulator, examples=60, wrong_type_only=True)
    steps = node._sim.step_count
    spin_until(executor, lambda: node._sim.step_count > steps, what='steps after the sets')


def test_simulator_refuses_an_absurd_eccentricity_and_keeps_stepping(ros):
    # Found by a random same-type set: y_d = 7.19e16 m was accepted and the next step divided
    # by zero, which ended the node. The eccentricity is now bounded by the shaft spacing.
    context, executor, add = ros
    node = add(_fast_simulator(context))
    result = node.set_parameters([Parameter('model.y_d', value=7.19e16)])[0]
    assert not result.successful
    assert 'half the shaft spacing' in result.reason
    steps = node._sim.step_count
    spin_until(executor, lambda: node._sim.step_count > steps + 100, what='steps after the set')


def test_simulator_survives_parameters_that_make_the_step_diverge(ros):
    # A valid but absurdly stiff spring: the frame's fastest mode (about 2.6e5 rad/s) is far
    # beyond RK4's stability limit at dt = 1 ms (|lambda dt| < 2.8), so the step blows up.
    context, executor, add = ros
    node = add(_fast_simulator(context))
    nominal = node.get_parameter('model.k_x').value
    spin_until(executor, lambda: node._sim.step_count > 100, what='running')
    assert node.set_parameters([Parameter('model.k_x', value=1e12)])[0].successful
    spin_until(executor, lambda: node._divergences > 0, what='the divergence caught')
    assert node.get_parameter('model.k_x').value == nominal
    assert node._sim.params.k_x == nominal
    assert np.isfinite(node._sim.state).all()
    steps = node._sim.step_count
    spin_until(executor, lambda: node._sim.step_count > steps + 1000, what='steps after the recovery')
    assert node._divergences == 1


def test_motor_refuses_garbage_parameters_and_keeps_running(ros):
    node, _ = _check_every_set_is_answered_and_kept_consistent(
        ros, lambda context: MotorNode(context=context, namespace=NAMESPACE), examples=40)
    assert node.get_parameter('initial_speed').value is not None
