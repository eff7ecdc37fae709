"""twin.sh --respawn: SIGKILL of the simulator, the drive and the logger, and what comes back.

One twin (logger on) for the module; each test kills one node and waits, bounded, for it to
come back. The simulator comes back from rest at simulation time 0 (as after a reset); the
drive comes back with the command in force and the setpoint applied; the logger continues the
same bag with a new split file.
"""

import os
import signal
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from twin_harness import Probe, Twin, domain_for, stamp_ns

from vibsep_ros import interface

DOMAIN_ID = domain_for(21)
NAMESPACE = '/respawn'
POSE_TOPIC = interface.resolve(NAMESPACE, interface.FRAME_POSE)
STATE_PERIOD_NS = 5_000_000  # the simulator's default 200 Hz state grid
# The bounds: poses back within 3 s of a simulator's SIGKILL; a killed logger loses
# at most the last second before the kill.
POSES_BACK_S = 3.0
# Longest delay seen between a new publisher's first message and a running subscriber's
# discovery of it (Fast DDS, this machine: 0.25-2.2 s in 2 of 6 trials), with margin.
DISCOVERY_LAG_S = 3.0
LOGGER_LOSS_S = 1.0
SPEED = 60.0


@pytest.fixture(scope='module')
def twin(tmp_path_factory):
    out = tmp_path_factory.mktemp('respawn')
    process = Twin(out / 'twin.log', '--namespace', NAMESPACE, '--respawn', '--no-monitor',
                   '--speed', '0', '--out', str(out / 'rec'), domain_id=DOMAIN_ID, logger=True)
    probe = Probe(DOMAIN_ID, NAMESPACE)
    try:
        probe.wait_for_twin()
        probe.command_speed(SPEED)
        probe.spin_until(lambda: probe.shaft_speed() > 0.9 * SPEED, 30.0, 'shafts at speed')
        yield process, probe, out / 'rec' / 'bag'
    finally:
        probe.close()
        process.kill()


def supervisor_status(probe):
    return probe.status(interface.SUPERVISOR_NODE) or {}


def test_killed_simulator_comes_back_from_rest_and_the_logger_notes_it(twin):
    process, probe, _ = twin
    probe.clear()
    probe.spin_until(lambda: len(probe.received[interface.FRAME_POSE]) > 10, 10.0, 'poses')
    before = stamp_ns(probe.received[interface.FRAME_POSE][-1].header.stamp)
    pid = process.newest_pid('simulator')
    # The restart is fast once the simulator's standby has done its imports.
    probe.spin_until(lambda: 'standby: simulator ready' in process.log(), 60.0, 'the standby')
    # The supervisor's node starts after the twin is up; its reports reach this probe only once
    # its writer has matched the probe (a report sent before is not delivered: volatile).
    probe.spin_until(lambda: supervisor_status(probe), 30.0, "the supervisor's reports")
    os.kill(pid, signal.SIGKILL)
    killed = time.monotonic()
    probe.clear()
    # From rest: the new simulator's stamps start again at 0.
    probe.spin_until(lambda: any(stamp_ns(m.header.stamp) < before
                                 for m in probe.received[interface.FRAME_POSE]),
                     POSES_BACK_S + 5.0, 'poses of the restarted simulator')
    received_at, message = min(
        ((t, m) for t, m in zip(probe.receive_times[interface.FRAME_POSE],
                                probe.received[interface.FRAME_POSE], strict=True)
         if stamp_ns(m.header.stamp) < before), key=lambda pair: pair[0])
    resumed_after = received_at - killed
    # The restarted simulator runs from rest at t = 0 in real time, so the first pose received
    # was published its stamp after the simulator's start: that start is when the twin's poses
    # resumed. This probe sees them later by its discovery of the new publisher, which lags by
    # up to ~2.2 s beside a running subscriber (measured; a DDS matter, not the respawn's).
    published_after = resumed_after - stamp_ns(message.header.stamp) * 1e-9
    print(f'poses back {resumed_after:.2f} s after the SIGKILL at this probe; the restarted '
          f'simulator published from {published_after:.2f} s')
    assert published_after < POSES_BACK_S
    assert resumed_after < POSES_BACK_S + DISCOVERY_LAG_S
    # From rest at t = 0, not from the last state: the stamps went back (the wait above), and
    # the first one received is no later than the wall time since the kill (real time from 0).
    # The probe may match the new publisher a second or two after its first poses.
    first = min(stamp_ns(m.header.stamp) for m in probe.received[interface.FRAME_POSE])
    assert first <= resumed_after * 1e9, (first, resumed_after)
    log = process.log()
    assert f'simulator exited with code {-signal.SIGKILL}; restarting it in 0.2 s' in log
    assert process.newest_pid('simulator') != pid
    # The supervisor counts the restart on /diagnostics, and said so while the node was down:
    # its reports arrive in order, so once the count is seen the earlier one is in too (the
    # probe may still be taking messages a moment after the first new pose).
    probe.spin_until(lambda: supervisor_status(probe).get('simulator restarts') == '1', 10.0,
                     'the restart on /diagnostics')
    arrays = probe.received[interface.DIAGNOSTICS]
    wanted = interface.resolve(NAMESPACE, interface.SUPERVISOR_NODE)
    states = [{kv.key: kv.value for kv in s.values} for a in arrays for s in a.status
              if s.name == wanted]
    assert any(s.get('simulator state') == 'restarting' for s in states), states
    # The drive kept its command and ramps the new simulator's shafts up to it.
    probe.spin_until(lambda: probe.shaft_speed() > 0.9 * SPEED, 30.0, 'shafts at speed again')
    # The logger noticed the restarted publisher (its numbering and its count started again).
    probe.spin_until(lambda: int((probe.status('logger') or {}).get(
        f'publisher restarts {POSE_TOPIC}', '0')) >= 1, 15.0, 'the logger noting the restart')


def test_killed_drive_comes_back_with_its_command_and_does_not_brake(twin):
    process, probe, _ = twin
    probe.command_speed(SPEED + 10.0)
    probe.spin_until(lambda: probe.shaft_speed() > 0.95 * (SPEED + 10.0), 30.0, 'new speed')
    probe.spin_for(1.0)  # settled at the new command
    steady = probe.shaft_speed()
    pid = process.newest_pid('motor')
    os.kill(pid, signal.SIGKILL)
    new_pid = process.newest_pid('motor', after=pid)
    assert f'motor exited with code {-signal.SIGKILL}' in process.log()
    probe.clear()
    probe.spin_until(lambda: (probe.status(interface.MOTOR_NODE) or {}).get(
        'commands_accepted') == '0', 30.0, 'diagnostics of the restarted drive')
    assert probe.status(interface.MOTOR_NODE)['speed_command_rad_s'] == f'{SPEED + 10.0:g}'
    probe.spin_for(1.0)
    speeds = [m.velocity[0] for m in probe.received[interface.JOINT_STATES]]
    # Without the setpoint handed back, the new drive's first setpoint (0) would brake the
    # shafts at the stall torque; with it they stay at speed.
    assert min(speeds) > 0.98 * steady, (min(speeds), steady)
    assert process.newest_pid('motor') == new_pid


def test_killed_logger_continues_the_bag_losing_at_most_the_last_second(twin):
    process, probe, bag = twin
    probe.clear()
    probe.spin_until(lambda: len(probe.received[interface.FRAME_POSE]) > 10, 10.0, 'poses')
    pid = process.newest_pid('logger')
    # The newest pose this probe has is no later than the newest the logger has.
    os.kill(pid, signal.SIGKILL)
    killed_stamp = stamp_ns(probe.received[interface.FRAME_POSE][-1].header.stamp)
    process.newest_pid('logger', after=pid)
    probe.clear()
    probe.spin_until(lambda: int((probe.status('logger') or {}).get(
        f'received {POSE_TOPIC}', '0')) > 200, 30.0, 'the restarted logger recording')
    assert process.stop() == 0, process.log()

    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == POSE_TOPIC]
        stamps = np.array([stamp_ns(reader.deserialize(raw, c.msgtype).header.stamp)
                           for c, _, raw in reader.messages(connections=connections)])
        counted = sum(1 for _ in reader.messages())
        assert counted == reader.message_count
    files = sorted(p.name for p in bag.glob('*.mcap'))
    assert files == ['bag_0.mcap', 'bag_1.mcap'], files
    # The simulator restarted once in this module (stamps went back once): look at the run
    # the logger was killed in, from the restart on.
    back = np.flatnonzero(np.diff(stamps) < 0)
    run = stamps[back[0] + 1:] if len(back) else stamps
    kept = run[run <= killed_stamp - int(LOGGER_LOSS_S * 1e9)]
    grid = np.arange(kept[0], kept[-1] + 1, STATE_PERIOD_NS)
    missing = np.setdiff1d(grid, kept)
    assert missing.size == 0, f'{missing.size} poses missing before the kill'
    assert kept[-1] >= killed_stamp - int(LOGGER_LOSS_S * 1e9) - STATE_PERIOD_NS
    assert run[-1] > killed_stamp + 1_000_000_000  # and the new split file goes on after it
