"""Floods: speed commands at 10 kHz and parameter sets at 100/s into the running twin.

The issue's run is 10 s of it; in the suite it lasts ``FLOOD_S`` (2 s: 20 000 commands and
200 parameter sets, on a 2-core machine shared with the rest of the suite);
``bash launch_scripts/flood.sh`` runs the full 10 s (``VIBSEP_FLOOD_S=10``) and prints the
figures. Checked: the drive ends on the last valid command, the logger loses no state
message (sequence numbers and the simulator's own counters), and the simulator keeps its
pace — or, if it fell behind (overruns), is back at RTF 1 right after.
"""

import math
import os
import time

import numpy as np
import pytest
import yaml
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import qos_profile_parameters
from twin_harness import Probe, Twin

from vibsep_ros import interface
from vibsep_ros.common.runtime import default_value
from vibsep_ros.interface import profiles
from vibsep_ros.nodes.simulator import PARAMETERS as SIMULATOR_PARAMETERS

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

NAMESPACE = '/flood'
FLOOD_S = float(os.environ.get('VIBSEP_FLOOD_S', '2'))
COMMAND_RATE_HZ = 10_000.0
PARAMETER_RATE_HZ = 100.0
LAST_COMMAND = 66.5  # rad/s, valid and unlike any other command sent
#: The simulator's tick, s: one tick in a 1 s report is the resolution of the achieved RTF.
TICK_S = default_value(SIMULATOR_PARAMETERS, 'states_per_tick') / default_value(SIMULATOR_PARAMETERS, 'state_rate')
#: Every fifth parameter set asks for this trail_duration, out of its range and refused.
OUT_OF_RANGE_TRAIL = -1.0
# Every tenth command is invalid (refused, the previous valid one stays).
INVALID = (math.nan, -1.0, 1e9, math.inf)
STATE_TOPICS = [interface.resolve(NAMESPACE, t) for t in (
    interface.FRAME_POSE, interface.FRAME_TWIST, interface.JOINT_STATES,
    interface.SIFTING_POINTS)] + [interface.resolve(NAMESPACE, t) for t in profiles.SENSOR_TOPICS]


def parameter(name, value):
    return Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def flood(probe, duration):
    """Commands at COMMAND_RATE_HZ and simulator parameter sets at PARAMETER_RATE_HZ.

    Returns
    -------
    tuple
        (commands sent, ``[(trail_duration requested, successful), ...]`` of the parameter
        sets in the order sent)
    """
    rng = np.random.default_rng(7)
    # The parameter services' own QoS (depth 1000): with the services default (10) a client
    # busy publishing loses answers that came in meanwhile.
    client = probe.node.create_client(SetParameters, interface.resolve(
        NAMESPACE, f'{interface.SIMULATOR_NODE}/set_parameters'), qos_profile=qos_profile_parameters)
    assert client.wait_for_service(timeout_sec=30.0)
    message = profiles.TOPICS[interface.SPEED_CMD][0]()
    sent = 0
    requested, futures = [], []
    started = time.monotonic()
    while (elapsed := time.monotonic() - started) < duration:
        while sent < elapsed * COMMAND_RATE_HZ:
            message.data = (INVALID[sent // 10 % len(INVALID)] if sent % 10 == 9
                            else float(rng.uniform(30.0, 90.0)))
            probe.speed.publish(message)
            sent += 1
        while len(requested) < elapsed * PARAMETER_RATE_HZ:
            # Every fifth set is out of range and refused; the others change the trails.
            index = len(requested)
            value = OUT_OF_RANGE_TRAIL if index % 5 == 4 else 0.4 + 0.1 * (index % 2)
            request = SetParameters.Request(parameters=[parameter('trail_duration', value)])
            requested.append(value)
            futures.append(client.call_async(request))
        probe.executor.spin_once(timeout_sec=0)
    probe.command_speed(LAST_COMMAND)
    probe.spin_until(lambda: all(f.done() for f in futures), 30.0, 'parameter answers')
    probe.node.destroy_client(client)
    return sent + 1, [(value, f.result().results[0].successful)
                      for value, f in zip(requested, futures, strict=True)]


@pytest.fixture
def twin(domain_id, tmp_path):
    process = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--no-monitor',
                   '--speed', '50', '--out', str(tmp_path / 'rec'), domain_id=domain_id,
                   logger=True)
    probe = Probe(domain_id, NAMESPACE)
    try:
        yield process, probe, tmp_path / 'rec'
    finally:
        probe.close()
        process.kill()


def simulator_reports(probe):
    wanted = interface.resolve(NAMESPACE, interface.SIMULATOR_NODE)
    return [{kv.key: kv.value for kv in s.values} for a in probe.received[interface.DIAGNOSTICS]
            for s in a.status if s.name == wanted]


def test_flood_of_commands_and_parameter_sets(twin):
    process, probe, recordings = twin
    probe.wait_for_twin()
    probe.spin_until(lambda: probe.shaft_speed() > 45.0, 30.0, 'the shafts at 50 rad/s')
    probe.spin_until(lambda: int((probe.status('logger') or {}).get('messages', '0')) > 0, 30.0,
                     'the logger recording')
    before = probe.fresh_status(interface.SIMULATOR_NODE)
    probe.clear()
    sent, answers = flood(probe, FLOOD_S)
    sets = len(answers)
    during = [float(r['real_time_factor_achieved']) for r in simulator_reports(probe)]

    # The drive ends on the last (valid) command and counted what it took.
    probe.spin_until(lambda: (probe.status(interface.MOTOR_NODE) or {}).get(
        'speed_command_rad_s') == f'{LAST_COMMAND:g}', 30.0, 'the last command in force')
    motor = probe.fresh_status(interface.MOTOR_NODE)
    taken = int(motor['commands_accepted']) + int(motor['commands_rejected'])
    assert 0 < taken <= sent
    # Each set answered as its value deserves: the out-of-range ones refused, all others taken.
    wrong = [(index, value, successful) for index, (value, successful) in enumerate(answers)
             if successful != (value != OUT_OF_RANGE_TRAIL)]
    assert not wrong, f'{len(wrong)} of {sets} parameter sets answered wrongly (index, value, successful): {wrong[:5]}'
    assert any(value == OUT_OF_RANGE_TRAIL for value, _ in answers)
    # The simulator is back at RTF 1 after (whatever it went through during the flood), to the
    # resolution of a 1 s report (one tick) and a millisecond of timer jitter.
    def recovered():
        return any(abs(float(r['real_time_factor_achieved']) - 1.0) <= TICK_S + 0.001
                   for r in simulator_reports(probe))

    probe.clear()
    flood_end = time.monotonic()
    probe.spin_until(recovered, 20.0, 'the simulator back at RTF 1')
    after = simulator_reports(probe)[-1]
    overruns = int(after['overruns']) - int(before['overruns'])
    print(f'flood {FLOOD_S:g} s: {sent} commands, drive took {taken} '
          f'({100 * taken / sent:.1f} %), {sets} parameter sets; simulator RTF during '
          f'{min(during, default=math.nan):.4f}..{max(during, default=math.nan):.4f}, '
          f'overruns {overruns}, RTF {after["real_time_factor_achieved"]} '
          f'{time.monotonic() - flood_end:.1f} s after')

    assert process.stop() == 0, process.log()
    summary = yaml.safe_load((recordings / 'bag_summary.yaml').read_text())
    for topic in STATE_TOPICS:
        stats = summary['topics'][topic]
        assert stats['received'] > 0, topic
        assert stats['lost'] == 0, (topic, stats)
