"""Benchmarks of the live twin (issue 4), printed as figures, never asserted.

1. CPU use of the simulator process at real-time factor 1 (1 kHz physics, 200 Hz state)
   over a window, against its peer: the same number of physics steps by the bare core in
   this process (the ratio is what ROS publishing costs on top of the physics);
   overruns and late ticks over the window.
2. Latency from a speed command to the changed setpoint on ``motor/setpoint`` (what the
   simulator's subscription receives), as seen by a subscriber on the same host.
3. Fastest sustained real-time factor: the achieved factor with ``real_time_factor = 0``
   (as fast as possible), with overruns.

    bash launch_scripts/bench_ros.sh [--window S] [--quick] [--png FILE]
"""

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import psutil
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests' / 'system'))
from twin_harness import Probe, Twin, stamp_ns  # noqa: E402  (the system tests' process harness)

from vibsep_core.integrate import FixedStepSimulator  # noqa: E402
from vibsep_ros import interface  # noqa: E402

DOMAIN_ID = 19
NAMESPACE = '/bench'


def cpu_seconds(process):
    times = process.cpu_times()
    return times.user + times.system


def newest_pose_ns(probe):
    return stamp_ns(probe.received[interface.FRAME_POSE][-1].header.stamp)


def measure_real_time(twin, probe, window):
    simulator = psutil.Process(twin.child_pid('simulator'))
    before = probe.fresh_status(interface.SIMULATOR_NODE)
    sim_start, cpu_start, wall_start = newest_pose_ns(probe), cpu_seconds(simulator), time.monotonic()
    per_second = []  # (CPU % of one core, achieved real-time factor) of each second
    with tqdm(total=round(window), unit='s', desc='RTF 1 window', file=sys.stderr) as bar:
        while time.monotonic() - wall_start < window:
            cpu, sim, wall = cpu_seconds(simulator), newest_pose_ns(probe), time.monotonic()
            probe.spin_for(1.0)
            elapsed = time.monotonic() - wall
            per_second.append((100.0 * (cpu_seconds(simulator) - cpu) / elapsed,
                               (newest_pose_ns(probe) - sim) * 1e-9 / elapsed))
            bar.update(1)
    cpu_used, wall = cpu_seconds(simulator) - cpu_start, time.monotonic() - wall_start
    sim_seconds = (newest_pose_ns(probe) - sim_start) * 1e-9
    after = probe.fresh_status(interface.SIMULATOR_NODE)
    return {
        'cpu_percent_of_one_core': 100.0 * cpu_used / wall,
        'cpu_s_per_sim_s': cpu_used / sim_seconds,
        'overruns': int(after['overruns']) - int(before['overruns']),
        'late_ticks': int(after['late_ticks']) - int(before['late_ticks']),
        'achieved_rtf': sim_seconds / wall,
        'sim_seconds': sim_seconds,
        'per_second': per_second,
    }


def bare_core_cpu_s_per_sim_s(sim_seconds, steps_per_call=5):
    """The peer: the same physics steps, 5 per call as the node does, without ROS."""
    simulator = FixedStepSimulator('exact')
    simulator.advance(1, 104.72)
    calls = round(sim_seconds / simulator.dt / steps_per_call)
    started = time.process_time()
    for _ in range(calls):
        simulator.advance(steps_per_call, 104.72)
    return (time.process_time() - started) / (calls * steps_per_call * simulator.dt)


def measure_latency(probe, repeats, last):
    """Seconds from publishing a speed command to the first setpoint that moved toward it.

    ``last`` is the setpoint in force (rad/s): the drive publishes only changes.
    """
    setpoints = probe.received[interface.SETPOINT]
    latencies = []
    for index in tqdm(range(repeats), desc='command latency', file=sys.stderr):
        probe.spin_for(0.3)
        last = setpoints[-1].data if setpoints else last
        target = 60.0 if index % 2 == 0 else 100.0
        count = len(setpoints)
        sent = time.monotonic()
        probe.command_speed(target)
        probe.spin_until(lambda: any(abs(m.data - last) > 1e-9
                                     for m in setpoints[count:]), 10.0, 'setpoint change')
        moved = next(i for i in range(count, len(setpoints))
                     if abs(setpoints[i].data - last) > 1e-9)
        latencies.append(probe.receive_times[interface.SETPOINT][moved] - sent)
    return latencies


def set_simulator_parameter(probe, name, value):
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    result = probe.call(SetParameters, f'{interface.SIMULATOR_NODE}/set_parameters',
                        request).results[0]
    if not result.successful:
        raise RuntimeError(result.reason)


def measure_fastest(probe, window):
    set_simulator_parameter(probe, 'real_time_factor', 0.0)
    probe.spin_for(1.0)
    before = probe.fresh_status(interface.SIMULATOR_NODE)
    sim_start, started = newest_pose_ns(probe), time.monotonic()
    probe.spin_for(window)
    rtf = (newest_pose_ns(probe) - sim_start) * 1e-9 / (time.monotonic() - started)
    after = probe.fresh_status(interface.SIMULATOR_NODE)
    set_simulator_parameter(probe, 'real_time_factor', 1.0)
    return rtf, int(after['overruns']) - int(before['overruns'])


def plot(real_time, latencies, path):
    """Save the per-second CPU use and real-time factor and the latency histogram as a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    cpu, rtf = zip(*real_time['per_second'])
    seconds = range(1, len(cpu) + 1)
    figure, (cpu_axes, rtf_axes, latency_axes) = pyplot.subplots(3, 1, figsize=(8, 9))
    cpu_axes.plot(seconds, cpu, marker='.')
    cpu_axes.axhline(30.0, color='tab:red', linestyle='--', label='target 30 %')
    cpu_axes.set(xlabel='wall time (s)', ylabel='simulator CPU (% of one core)',
                 title='Live twin at real-time factor 1 (1 kHz physics, 200 Hz state)')
    cpu_axes.legend()
    rtf_axes.plot(seconds, rtf, marker='.', color='tab:green')
    rtf_axes.set(xlabel='wall time (s)', ylabel='achieved real-time factor')
    latency_axes.hist([1e3 * value for value in latencies], bins=20)
    latency_axes.set(xlabel='speed command -> setpoint latency (ms)', ylabel='commands')
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    pyplot.close(figure)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--window', type=float, default=60.0,
                        help='seconds of the real-time CPU window (default %(default)s)')
    parser.add_argument('--quick', action='store_true', help='10 s window, fewer repeats')
    parser.add_argument('--png', type=Path, default=Path('out/bench_ros.png'),
                        help='picture of the figures (default %(default)s)')
    args = parser.parse_args()
    window = 10.0 if args.quick else args.window
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
    log = Path(tempfile.mkdtemp(prefix='vibsep_bench_')) / 'twin.log'
    twin = Twin(log, '--namespace', NAMESPACE, '--speed', '104.72', domain_id=DOMAIN_ID)
    probe = Probe(DOMAIN_ID, NAMESPACE)
    try:
        probe.wait_for_twin()
        probe.spin_until(lambda: probe.shaft_speed() > 100.0, 60.0, 'run-up to 104.72 rad/s')
        probe.spin_for(2.0)
        real_time = measure_real_time(twin, probe, window)
        setpoint = probe.received[interface.SETPOINT][-1].data
        probe.clear()
        latencies = measure_latency(probe, 10 if args.quick else 30, setpoint)
        fastest_rtf, fastest_overruns = measure_fastest(probe, 5.0 if args.quick else 10.0)
        code = twin.stop()
    finally:
        probe.close()
        twin.kill()
    bare = bare_core_cpu_s_per_sim_s(real_time['sim_seconds'])

    print(f'vibsep live twin benchmark ({os.cpu_count()} cores; 1 kHz physics, 200 Hz state, '
          f'10 Hz markers; one subscriber to every topic)')
    print(f"  real time, {window:.0f} s window: simulator CPU "
          f"{real_time['cpu_percent_of_one_core']:.1f} % of one core (target < 30 %), "
          f"achieved RTF {real_time['achieved_rtf']:.4f}, overruns {real_time['overruns']}, "
          f"late ticks {real_time['late_ticks']}")
    print(f"  CPU per simulated second: node {real_time['cpu_s_per_sim_s'] * 1e3:.1f} ms, "
          f"bare core {bare * 1e3:.1f} ms, ratio node/core "
          f"{real_time['cpu_s_per_sim_s'] / bare:.1f}")
    print(f'  speed command -> setpoint: median {statistics.median(latencies) * 1e3:.1f} ms, '
          f'max {max(latencies) * 1e3:.1f} ms over {len(latencies)} commands '
          f'(the drive steps once per joint state, 5 ms of simulation time)')
    print(f'  fastest sustained real-time factor (real_time_factor 0): {fastest_rtf:.1f} '
          f'(overruns {fastest_overruns})')
    print(f'  twin stopped with exit code {code}')
    plot(real_time, latencies, args.png)
    print(f'  picture: {args.png}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
