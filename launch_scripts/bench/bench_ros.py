"""Benchmarks of the live twin (issues 4, 9, 11), printed as figures, never asserted.

1. CPU use of the simulator and motor processes at real-time factor 1 (1 kHz physics, 200 Hz
   state, 10 Hz markers, four 500 Hz IMUs), from /proc over a window, against their peer: the
   same number of physics steps by the bare core in this process (the ratio is what ROS costs
   on top of the physics); overruns and late ticks over the window. Then the same without
   the IMUs (``--no-sensors``): what the sensors cost.
2. Time from starting ``twin.sh`` to the first pose on the topic.
3. Latency from a speed command to the changed setpoint on ``motor/setpoint`` (what the
   simulator's subscription receives), as seen by a subscriber on the same host.
4. Fastest sustained real-time factor: the achieved factor with ``real_time_factor = 0``
   (as fast as possible), with overruns.
5. The whole twin: a full ``twin.sh --process-per-node`` at default rates (logger, visualizer,
   monitor, diagnosis, four IMUs), each process's CPU % of one core from /proc over the window,
   its ratio to the bare physics of item 1, and the total.
6. ``--fleet``: the largest number N of full twins (``twin.sh --fleet N``: each with its own
   namespace, logger, Rerun recorder, monitor and diagnosis, by default the whole twin in one
   process; ``--shared``: those four in one process per twin, the simulator and motor apart;
   ``--process-per-node``: six processes per twin) that
   hold RTF 1 with 0 overruns and 0 lost messages on the reliable topics (best-effort
   ``/clock`` losses are printed) over the window (default 60 s), trying N = 1, 2, ...
   (from ``--min-twins``); N = 1 to 3 are always run, and the CPU per twin of each N is
   printed with its ratio to N = 1 (launch_scripts/bench/bench_fleet.sh).
7. ``--compare``: one full twin in each process layout (``--process-per-node``, ``--shared``,
   one process) in turns, ``--repeats`` rounds of a window each: CPU of one twin, RTF,
   overruns, lost, per layout and round (a loaded machine's drift falls on every layout alike).

    bash launch_scripts/bench/bench_ros.sh [--window S] [--quick] [--png FILE]
    bash launch_scripts/bench/bench_ros.sh --fleet [--shared | --process-per-node] [--window S]
                                           [--min-twins N] [--max-twins N]
    bash launch_scripts/bench/bench_ros.sh --compare [--window S] [--repeats R]
"""

import argparse
import itertools
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'tests' / 'system'))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py
from machine import cpu_model, steal_s
from twin_harness import TWIN_SH, Probe, Twin, stamp_ns

from vibsep_core.integrate import FixedStepSimulator
from vibsep_ros import interface
from vibsep_ros.common import shedding
from vibsep_ros.interface import profiles
from vibsep_ros.supervisor.identity import started

# Another domain (VIBSEP_BENCH_DOMAIN) keeps two benchmarks on one machine apart. The benchmarks'
# domains are 200-232, which the test suite never hands out (tests/conftest.py).
DOMAIN_ID = int(os.environ.get('VIBSEP_BENCH_DOMAIN', '200'))
NAMESPACE = '/bench'


def cpu_seconds(process):
    times = process.cpu_times()
    return times.user + times.system


def newest_pose_ns(probe):
    return stamp_ns(probe.received[interface.FRAME_POSE][-1].header.stamp)


def measure_real_time(twin, probe, window, desc='RTF 1 window'):
    simulator = psutil.Process(twin.child_pid('simulator'))
    motor = psutil.Process(twin.child_pid('motor'))
    before = probe.fresh_status(interface.SIMULATOR_NODE)
    motor_start = cpu_seconds(motor)
    sim_start, cpu_start, wall_start = newest_pose_ns(probe), cpu_seconds(simulator), time.monotonic()
    per_second = []  # (CPU % of one core, achieved real-time factor) of each second
    with tqdm(total=round(window), unit='s', desc=desc, file=sys.stderr) as bar:
        while time.monotonic() - wall_start < window:
            cpu, sim, wall = cpu_seconds(simulator), newest_pose_ns(probe), time.monotonic()
            probe.spin_for(1.0)
            elapsed = time.monotonic() - wall
            per_second.append((100.0 * (cpu_seconds(simulator) - cpu) / elapsed,
                               (newest_pose_ns(probe) - sim) * 1e-9 / elapsed))
            bar.update(1)
    cpu_used, wall = cpu_seconds(simulator) - cpu_start, time.monotonic() - wall_start
    motor_used = cpu_seconds(motor) - motor_start
    sim_seconds = (newest_pose_ns(probe) - sim_start) * 1e-9
    after = probe.fresh_status(interface.SIMULATOR_NODE)
    return {
        'cpu_percent_of_one_core': 100.0 * cpu_used / wall,
        'motor_cpu_percent_of_one_core': 100.0 * motor_used / wall,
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
        probe.spin_until(lambda last=last, count=count: any(
            abs(m.data - last) > 1e-9 for m in setpoints[count:]), 10.0, 'setpoint change')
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

    cpu, rtf = zip(*real_time['per_second'], strict=True)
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


def start_twin(log_dir, *args):
    """A twin (simulator and motor, no recorders), its probe, and seconds to the first pose."""
    started = time.monotonic()
    twin = Twin(Path(log_dir) / 'twin.log', '--namespace', NAMESPACE, '--speed', '104.72', *args,
                domain_id=DOMAIN_ID)
    probe = Probe(DOMAIN_ID, NAMESPACE)
    try:
        probe.spin_until(lambda: probe.received[interface.FRAME_POSE], 90.0, 'the first pose')
        first_pose_s = time.monotonic() - started
        probe.wait_for_twin()
        probe.spin_until(lambda: probe.shaft_speed() > 100.0, 60.0, 'run-up to 104.72 rad/s')
        probe.spin_for(2.0)
    except BaseException:
        probe.close()
        twin.kill()
        raise
    return twin, probe, first_pose_s


def percent_line(name, percent, bare_percent, target):
    return (f'  {name:<22} {percent:5.1f} % of one core  ({percent / bare_percent:5.0f} x the bare '
            f'physics; target <= {target:g} %)')


#: Issue 9's per-node targets, % of one core (the simulator's with the IMUs: issue 11).
WHOLE_TWIN_TARGETS = {'simulator': 20.0, 'visualizer': 12.0, 'logger': 10.0, 'motor': 3.0}
ISSUE_9_TOTAL_TARGET = 40.0


def print_whole_twin(whole, window, bare_percent, log_dir):
    """Print each process of a full ``twin.sh`` (``run_full_twins(1, ...)``) against the bare physics."""
    if whole is None:
        print(f'  full twin.sh: did not reach steady running (log {log_dir}/fleet_1.log)')
        return
    rows, cpu, _ = whole
    print(f'  full twin.sh (default config: logger, visualizer, monitor, diagnosis, four IMUs), '
          f'per process over {window:.0f} s; {row_line(rows)}:')
    for name, percent in sorted(cpu.items(), key=lambda item: -item[1]):
        target = WHOLE_TWIN_TARGETS.get(name)
        print(f'    {name:<12} {percent:5.1f} % of one core  ({percent / bare_percent:5.0f} x the '
              f'bare physics' + (f'; target <= {target:g} %)' if target else ')'))
    issue_9 = sum(cpu.get(name, 0.0) for name in WHOLE_TWIN_TARGETS)
    print(f'    {"issue 9 four":<12} {issue_9:5.1f} %  ({issue_9 / bare_percent:5.0f} x; simulator, '
          f'visualizer, logger, motor; target <= {ISSUE_9_TOTAL_TARGET:g} %)')
    total = sum(cpu.values())
    print(f'    {"whole twin":<12} {total:5.1f} %  ({total / bare_percent:5.0f} x; every process '
          f'above, the supervisor included)')


def main_twin(args):
    window = 10.0 if args.quick else args.window
    log_dir = tempfile.mkdtemp(prefix='vibsep_bench_')
    twin, probe, first_pose_s = start_twin(log_dir)
    try:
        real_time = measure_real_time(twin, probe, window, 'RTF 1, four IMUs')
        setpoint = probe.received[interface.SETPOINT][-1].data
        probe.clear()
        latencies = measure_latency(probe, 10 if args.quick else 30, setpoint)
        fastest_rtf, fastest_overruns = measure_fastest(probe, 5.0 if args.quick else 10.0)
        code = twin.stop()
    finally:
        probe.close()
        twin.kill()
    twin, probe, _ = start_twin(log_dir, '--no-sensors')
    try:
        no_sensors = measure_real_time(twin, probe, window, 'RTF 1, no IMUs')
        twin.stop()
    finally:
        probe.close()
        twin.kill()
    whole = run_full_twins(1, window, log_dir, flags=LAYOUTS['six processes'])
    bare = bare_core_cpu_s_per_sim_s(real_time['sim_seconds'])
    bare_percent = 100.0 * bare  # at RTF 1 one simulated second per wall second

    print(f'vibsep live twin benchmark ({cpu_model()}; 1 kHz physics, '
          f'200 Hz state, 10 Hz markers, four 500 Hz IMUs; one subscriber to every topic)')
    print(f'  CPU from /proc over {window:.0f} s at RTF 1, against the bare physics '
          f'({bare_percent:.2f} % of one core, {bare * 1e3:.2f} ms per simulated second):')
    print(percent_line('simulator, no IMUs', no_sensors['cpu_percent_of_one_core'], bare_percent, 12))
    print(percent_line('simulator, four IMUs', real_time['cpu_percent_of_one_core'], bare_percent, 20))
    print(percent_line('motor', real_time['motor_cpu_percent_of_one_core'], bare_percent, 3))
    print(f"  the four IMUs cost {real_time['cpu_percent_of_one_core'] - no_sensors['cpu_percent_of_one_core']:.1f}"
          ' % of one core (2000 Imu messages a second)')
    for label, run in (('four IMUs', real_time), ('no IMUs', no_sensors)):
        print(f"  {label}: achieved RTF {run['achieved_rtf']:.4f}, overruns {run['overruns']}, "
              f"late ticks {run['late_ticks']}")
    print_whole_twin(whole, window, bare_percent, log_dir)
    print(f'  first pose on the topic {first_pose_s:.2f} s after starting twin.sh (target <= 3 s)')
    print(f'  speed command -> setpoint: median {statistics.median(latencies) * 1e3:.1f} ms, '
          f'max {max(latencies) * 1e3:.1f} ms over {len(latencies)} commands '
          f'(the drive steps every 20 ms over the newest joint state)')
    print(f'  fastest sustained real-time factor (real_time_factor 0): {fastest_rtf:.1f} '
          f'(overruns {fastest_overruns})')
    print(f'  twin stopped with exit code {code}')
    plot(real_time, latencies, args.png)
    print(f'  picture: {args.png}')
    return 0


RECEIVED_KEY = '_received_monotonic_s'  # added to each kept status: when it arrived


class DiagnosticsWatch:
    """Newest values of every /diagnostics status, by status name (a light probe)."""

    def __init__(self, domain_id):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.node = Node('fleet_probe', context=self.context)
        self.executor.add_node(self.node)
        self.history = {}  # status name -> list of value dicts
        self.node.create_subscription(DiagnosticArray, interface.DIAGNOSTICS, self._keep,
                                      profiles.DIAGNOSTICS_QOS)

    def _keep(self, array):
        received = time.monotonic()
        for status in array.status:
            self.history.setdefault(status.name, []).append(
                {kv.key: kv.value for kv in status.values} | {RECEIVED_KEY: received})

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def node_pids(log_path):
    """``{node name: pid}`` of every node the supervisor reported starting in ``log_path``."""
    return {start.name: start.pid for start in started(Path(log_path).read_text(errors='replace'))}


def process_tree_cpu_s(pid, exclude=()):
    """CPU s (user + system, /proc) used so far by ``pid`` and its descendants other than the
    pids in ``exclude`` (and theirs), None once ``pid`` is gone."""
    try:
        root = psutil.Process(pid)
        tree = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return None
    excluded = set(exclude)
    total = 0.0
    for process in tree:
        try:
            if process.pid in excluded or excluded & {p.pid for p in process.parents()}:
                continue
            total += cpu_seconds(process)
        except psutil.NoSuchProcess:  # a child that ended in between used nothing more
            continue
    return total


#: The process layouts of a twin: name -> twin.sh flags.
LAYOUTS = {'six processes': ('--process-per-node',), 'shared': ('--shared',), 'one process': ()}


def run_full_twins(count, window, out_dir, alongside=None, flags=()):
    """Run ``twin.sh --fleet count`` (``count`` 1: a plain ``twin.sh``) at default rates.

    Once every simulator is up to speed and every logger reports, measures over ``window`` s:
    per twin the smallest achieved real-time factor of the simulator's reports, its overruns
    and the logger's lost messages; per process (the supervisor and every node, with their
    children) its CPU % of one core from /proc. ``flags``: twin.sh's layout flags
    (:data:`LAYOUTS`: ``--process-per-node``, ``--shared``; none for the default, one process
    per twin). ``alongside``:
    ``{name: pid}`` of other processes (and their children) measured in the same window, their
    CPU % returned under those names (bench_floor.py's floor).

    Returns
    -------
    (list of dict, dict) or None
        Rows ``namespace, min_rtf, overruns, lost`` and ``{process name: CPU %}``; None when
        the twins did not reach steady running within 120 s.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))
    run_name = f'fleet_{count}' + ''.join('_' + flag.strip('-').replace('-', '_') for flag in flags)
    run_name = next_free(Path(out_dir), run_name)
    log_path = Path(out_dir) / f'{run_name}.log'
    log = open(log_path, 'wb')
    process = subprocess.Popen(
        ['bash', str(TWIN_SH), '--namespace', NAMESPACE, '--fleet', str(count),
         *flags, '--out', str(Path(out_dir) / run_name)], env=env, stdout=log,
        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    watch = DiagnosticsWatch(DOMAIN_ID)
    names = [f'{NAMESPACE}_{i}' if count > 1 else NAMESPACE for i in range(1, count + 1)]
    try:
        deadline = time.monotonic() + 120.0
        # Steady running: every simulator up to speed and every logger reporting.
        while not all(watch.history.get(f'{ns}/simulator') and float(
                watch.history[f'{ns}/simulator'][-1]['shaft_speed_rad_s']) > 100.0
                and watch.history.get(f'{ns}/logger') for ns in names):
            if time.monotonic() > deadline or process.poll() is not None:
                return None
            watch.spin_for(0.5)
        watch.spin_for(3.0)
        start = {ns: (watch.history[f'{ns}/simulator'][-1], len(watch.history[f'{ns}/simulator']))
                 for ns in names}
        nodes = node_pids(log_path)
        # The supervisor on its own: its children are the nodes, each measured with theirs.
        pids = {'supervisor': (process.pid, tuple(nodes.values())),
                **{name: (pid, ()) for name, pid in nodes.items()},
                **{name: (pid, ()) for name, pid in (alongside or {}).items()}}
        cpu_start = {name: process_tree_cpu_s(*pid) for name, pid in pids.items()}
        wall_start = time.monotonic()
        steals = [(wall_start, steal_s())]  # (monotonic s, steal s since boot) each second
        for _ in tqdm(range(round(window)), desc=f'{count} twin{"s" if count > 1 else ""}',
                      unit='s', file=sys.stderr):
            watch.spin_for(1.0)
            steals.append((time.monotonic(), steal_s()))
        wall = time.monotonic() - wall_start
        cpu_end = {name: process_tree_cpu_s(*pid) for name, pid in pids.items()}
        cpu = {name: 100.0 * (cpu_end[name] - cpu_start[name]) / wall for name in pids
               if cpu_start[name] is not None and cpu_end[name] is not None}
        stolen = stolen_per_second(steals)
        rows = []
        for ns in names:
            first, index = start[ns]
            statuses = watch.history[f'{ns}/simulator'][index:]
            last = statuses[-1]
            logger = watch.history[f'{ns}/logger'][-1]
            worst = max(statuses, key=lambda s: float(s['worst_lag_ms']))
            rows.append({'namespace': ns,
                         'min_rtf': min(float(s['real_time_factor_achieved']) for s in statuses),
                         'worst_lag_ms': float(worst['worst_lag_ms']),
                         # Steal in the second before the worst report arrived (its span).
                         'steal_at_worst': steal_before(stolen, worst[RECEIVED_KEY]),
                         # Simulation time over wall time across the window (report arrivals).
                         'mean_rtf': (float(last['sim_time_s']) - float(first['sim_time_s']))
                         / (last[RECEIVED_KEY] - first[RECEIVED_KEY]),
                         'overruns': int(last['overruns']) - int(first['overruns']),
                         # /clock is best effort (ROS convention): printed, not failed.
                         'clock_lost': int(logger.get(f'lost {interface.CLOCK}', '0')),
                         'lost': int(logger.get('lost', '-1'))
                         - int(logger.get(f'lost {interface.CLOCK}', '0'))})
        return rows, cpu, stolen
    finally:
        watch.close()
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGINT)
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
        log.close()


def stolen_per_second(samples):
    """``[(end monotonic s, % of one core stolen by the hypervisor over the second before)]``
    from ``[(monotonic s, steal s since boot)]``; [] where the kernel does not count steal."""
    if any(steal is None for _, steal in samples):
        return []
    return [(t1, 100.0 * (s1 - s0) / (t1 - t0))
            for (t0, s0), (t1, s1) in itertools.pairwise(samples)]


def steal_before(stolen, when):
    """% of one core stolen over the sampled second that holds monotonic time ``when`` - 0.5 s
    (a report covers the second before it arrives), None outside the samples."""
    for end, percent in stolen:
        if end - 1.0 <= when - 0.5 < end:
            return percent
    return None


def steal_line(stolen):
    """What the hypervisor took over a window, for people ('' where the kernel does not say)."""
    if not stolen:
        return ''
    percents = [percent for _, percent in stolen]
    return (f'; stolen by the hypervisor: mean {statistics.fmean(percents):.1f} %, '
            f'worst second {max(percents):.1f} % of one core')


def next_free(directory, name):
    """``name``, or ``name_2``, ``name_3`` ... if a log of that name is in ``directory``."""
    candidate, number = name, 1
    while (directory / f'{candidate}.log').exists():
        number += 1
        candidate = f'{name}_{number}'
    return candidate


def holds(rows):
    """Whether every twin held RTF 1 (>= 0.99 each report), 0 overruns and 0 lost on the
    reliable topics."""
    return all(r['min_rtf'] >= 0.99 and r['overruns'] == 0 and r['lost'] == 0 for r in rows)


#: A state published later than this is late for real time: the simulator's own threshold of
#: overload (50 ms, 10 states at 200 Hz).
REAL_TIME_LAG_MS = 1e3 * shedding.SIMULATOR_SETTINGS.high


def holds_in_real_time(rows):
    """:func:`holds` with the window's mean RTF within 0.1 % of 1 and no state published more
    than :data:`REAL_TIME_LAG_MS` late, instead of every 1 s report's RTF >= 0.99: the simulator
    advances in ticks (40 ms by default: eight states at 200 Hz), so a report that falls just
    before a tick instead of just after it reads 0.96 with no state late at all."""
    return all(abs(r['mean_rtf'] - 1.0) < 1e-3 and r['worst_lag_ms'] <= REAL_TIME_LAG_MS
               and r['overruns'] == 0 and r['lost'] == 0 for r in rows)


def row_line(rows):
    return '; '.join(f"{r['namespace']} RTF min {r['min_rtf']:.3f} mean {r['mean_rtf']:.4f}, "
                     f"worst lag {r['worst_lag_ms']:.1f} ms"
                     + ('' if r['steal_at_worst'] is None else f" (steal {r['steal_at_worst']:.0f} %)")
                     + f", overruns {r['overruns']}, "
                     f"lost {r['lost']}" + (f" (/clock {r['clock_lost']})" if r['clock_lost'] else '')
                     for r in rows)


def cpu_by_node(cpu):
    """``{node kind: CPU %}`` summed over the twins (``logger_1`` + ``logger_2`` ... -> logger)."""
    kinds = {}
    for name, percent in cpu.items():
        kind = name.rsplit('_', 1)[0] if name.rsplit('_', 1)[-1].isdigit() else name
        kinds[kind] = kinds.get(kind, 0.0) + percent
    return kinds


def cpu_line(cpu):
    """``name percent, ...`` of ``{name: % of one core}``, the dearest first."""
    return ', '.join(f'{name} {percent:.1f}' for name, percent in sorted(cpu.items(), key=lambda item: -item[1]))


def main_fleet(args):
    out_dir = Path(tempfile.mkdtemp(prefix='vibsep_fleet_'))
    window = 10.0 if args.quick else args.window
    flags = LAYOUTS['six processes' if args.process_per_node else 'shared' if args.shared else 'one process']
    if args.realtime_priority:
        flags = (*flags, '--realtime-priority', str(args.realtime_priority))
    print(f'vibsep fleet benchmark ({cpu_model()}): twin.sh --fleet N'
          f'{"".join(" " + flag for flag in flags)}, every twin with its logger, Rerun recorder, '
          f'monitor and diagnosis, {window:.0f} s per N; holds = RTF 1 (>= 0.99 every report), '
          f'0 overruns, 0 lost on the reliable topics; CPU from /proc per twin (all processes / N)')
    largest, largest_in_real_time, per_twin_1, failed = 0, 0, None, False
    # N = 1 .. 3 are always run: their CPU per twin is the ratio that a loaded machine keeps;
    # beyond, while either criterion still holds.
    for count in range(args.min_twins, args.max_twins + 1):
        if count > 3 and failed and largest_in_real_time < count - 1:
            break
        load = os.getloadavg()[0]
        measured = run_full_twins(count, window, out_dir, flags=flags)
        if measured is None:
            print(f'  N = {count}: did not reach steady running (logs in {out_dir})')
            break
        rows, cpu, stolen = measured
        per_twin = sum(cpu.values()) / count
        if count == 1:
            per_twin_1 = per_twin
        by_node = cpu_by_node(cpu)
        print(f'  N = {count} (load average {load:.1f} at the start): {row_line(rows)}'
              f'  -> {"holds" if holds(rows) else "fails"}'
              f'{", in real time" if holds_in_real_time(rows) else ", not in real time"}')
        ratio = '' if per_twin_1 is None else f' ({per_twin / per_twin_1:.2f} x N = 1)'
        print(f'         CPU per twin {per_twin:.1f} % of one core{ratio}; '
              f'all {count}: {sum(cpu.values()):.1f} % ({cpu_line(by_node)}){steal_line(stolen)}')
        if holds(rows) and not failed:
            largest = count
        if holds_in_real_time(rows) and (largest_in_real_time == count - 1 or count == args.min_twins):
            largest_in_real_time = count
        failed = failed or not holds(rows)
    print(f'  largest fleet holding RTF 1, 0 overruns, 0 lost for {window:.0f} s: N = {largest} '
          f'(target >= 5)')
    print(f'  largest fleet in real time (mean RTF within 0.1 % of 1, no state more than '
          f'{REAL_TIME_LAG_MS:.0f} ms late), 0 overruns, 0 lost: N = {largest_in_real_time}')
    return 0


def main_compare(args):
    """One full twin in each layout of :data:`LAYOUTS`, in turns (item 7)."""
    out_dir = Path(tempfile.mkdtemp(prefix='vibsep_layouts_'))
    window = 10.0 if args.quick else args.window
    print(f'vibsep process layouts ({cpu_model()}): one full twin.sh at default rates per layout, '
          f'{window:.0f} s each, {args.repeats} rounds in turns; CPU of the whole twin from /proc, '
          f'% of one core (logs in {out_dir})')
    totals = {name: [] for name in LAYOUTS}
    for round_number in range(1, args.repeats + 1):
        for name, flags in LAYOUTS.items():
            load = os.getloadavg()[0]
            measured = run_full_twins(1, window, out_dir, flags=flags)
            if measured is None:
                print(f'  round {round_number}, {name}: did not reach steady running')
                continue
            rows, cpu, stolen = measured
            totals[name].append(sum(cpu.values()))
            print(f'  round {round_number}, {name} (load {load:.1f}): {sum(cpu.values()):.1f} % '
                  f'({cpu_line(cpu)}); {row_line(rows)}{steal_line(stolen)}')
    for name, values in totals.items():
        if values:
            print(f'  {name}: mean {statistics.fmean(values):.1f} % (' + ', '.join(
                f'{value:.1f}' for value in values) + ')')
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--window', type=float, default=None,
                        help='seconds of each measuring window (default 30; 60 with --fleet)')
    parser.add_argument('--quick', action='store_true', help='10 s windows, fewer repeats')
    parser.add_argument('--png', type=Path, default=Path('out/bench_ros.png'),
                        help='picture of the figures (default %(default)s)')
    parser.add_argument('--fleet', action='store_true',
                        help='find the largest fleet of full twins that holds real time')
    parser.add_argument('--min-twins', type=int, default=1,
                        help='smallest fleet tried with --fleet (default %(default)s)')
    parser.add_argument('--max-twins', type=int, default=8,
                        help='largest fleet tried with --fleet (default %(default)s)')
    layout = parser.add_mutually_exclusive_group()
    layout.add_argument('--one-process', action='store_true',
                        help='with --fleet: twin.sh\'s default layout, each whole twin in one '
                        'process (the default here too)')
    layout.add_argument('--shared', action='store_true',
                        help='with --fleet: twin.sh --shared (each twin\'s logger, visualizer, '
                        'monitor and diagnosis in one process)')
    layout.add_argument('--process-per-node', action='store_true',
                        help='with --fleet: twin.sh --process-per-node (six processes per twin)')
    parser.add_argument('--realtime-priority', type=int, default=0, metavar='P',
                        help='with --fleet: twin.sh --realtime-priority P (the physics threads '
                        'under SCHED_FIFO; default 0: normal scheduling)')
    parser.add_argument('--compare', action='store_true',
                        help='one twin in each process layout (--process-per-node, --shared, '
                        'one process) in turns')
    parser.add_argument('--repeats', type=int, default=2,
                        help='rounds of --compare (default %(default)s)')
    args = parser.parse_args()
    if args.window is None:
        args.window = 60.0 if args.fleet else 30.0
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
    if args.compare:
        return main_compare(args)
    return main_fleet(args) if args.fleet else main_twin(args)


if __name__ == '__main__':
    sys.exit(main())
