"""Soak run of the full twin (logger and Rerun on): does it keep everything for the duration?

    bash launch_scripts/soak.sh [--duration 600] [--out DIR] [--process-per-node]

Runs ``twin.sh`` in its own DDS domain until its bag has recorded poses for D s (then
Ctrl-C, as a user stops it), samples every process's resident memory and CPU from ``/proc`` every
5 s, and at the end prints and checks

- 0 lost messages on the reliable topics in ``bag_summary.yaml`` (losses of best-effort
  ``/clock`` are printed, not failed: ROS clocks are best effort by convention), no gap
  against any publisher's counter, and every pose the simulator counted as published between
  its first and last ``/diagnostics`` in the bag is in the bag;
- the achieved real-time factor (simulation time against the bag's receive times of the
  simulator's first and last reports) is 1.000 and the simulator counted 0 overruns;
- the bag holds 200 poses a second of its recorded span (the simulator's publication times)
  within 0.5 %, and for runs of 5 min or more 200 x D within 0.5 % (shorter runs print it:
  the start detection alone is up to a second);
- each process's RSS (the twin's one process by default) grows by less than 5 % from minute 2
  to the end (runs shorter than 6 min use the window from two thirds of the duration, said in
  the output; never from before the diagnosis node's first analysis, some 30 s in, which adds
  ~50 MiB once). ``--process-per-node`` runs each node in a process of its own, so that the
  growth is told per node.

Exit code 0 when every check passes, 1 otherwise (2 for bad arguments).
"""

from __future__ import annotations

import argparse
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import yaml
from machine import cpu_model

REPO = Path(__file__).resolve().parents[1]
SAMPLE_PERIOD_S = 5.0
STATE_RATE_HZ = 200.0
POSE_COUNT_TOLERANCE = 0.005
RSS_GROWTH_LIMIT = 0.05
RTF_TOLERANCE = 0.0005  # prints as 1.000
NAMESPACE = '/soak'
START_TIMEOUT_S = 120.0
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
PAGE_KB = os.sysconf('SC_PAGE_SIZE') // 1024


def sample_process(pid: int) -> tuple[float, float] | None:
    """``(RSS MiB, CPU s used so far)`` of ``pid`` from /proc, None once it is gone."""
    try:
        statm = Path(f'/proc/{pid}/statm').read_text().split()
        stat = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    rss_mib = int(statm[1]) * PAGE_KB / 1024
    cpu_s = (int(stat[11]) + int(stat[12])) / CLOCK_TICKS  # utime, stime (fields 14, 15)
    return rss_mib, cpu_s


def rss_window_start(duration_s: float) -> float:
    """Start of the RSS growth window, s of recording: minute 2, or two thirds of a run
    shorter than 6 min (the diagnosis node's first analysis, ~30 s in, adds ~50 MiB once)."""
    return 120.0 if duration_s >= 360.0 else duration_s * 2.0 / 3.0


def first_estimate_s(bag: Path, namespace: str) -> float | None:
    """When the diagnosis node's first estimate came, s after the bag's first pose (receive
    times), None if none did.

    Its first analysis adds ~50 MiB once. It runs on the node's wall-clock period once the
    node holds its window of samples, both counted from the node's start, which follows the
    first pose by as long as this machine takes to start a Python node: it is found here
    instead of assumed at ~30 s.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from vibsep_ros import interface
    from vibsep_ros.bag.reader import bag_files, iter_messages

    pose_topic = interface.resolve(namespace, interface.FRAME_POSE)
    diagnosis = interface.resolve(namespace, interface.DIAGNOSIS_NODE)
    estimates = interface.published_count_key(interface.MONITOR_HEALTH)
    first_pose = None
    for topic, log_time, data in iter_messages(bag_files(bag), [pose_topic, interface.DIAGNOSTICS]):
        if topic == pose_topic:
            first_pose = log_time if first_pose is None else first_pose
            continue
        for status in deserialize_message(bytes(data), DiagnosticArray).status:
            if status.name == diagnosis and first_pose is not None and any(
                    kv.key == estimates and int(kv.value) > 0 for kv in status.values):
                return (log_time - first_pose) * 1e-9
    return None


def rss_growth(samples: list[tuple[float, float, float]], window_start_s: float) -> float:
    """Relative RSS growth from the first sample at or after ``window_start_s`` to the last."""
    window = [rss for t, rss, _ in samples if t >= window_start_s]
    return (window[-1] - window[0]) / window[0]


def recorded_poses(bag: Path, namespace: str) -> int:
    """Poses the logger's ``metadata.yaml`` says are in the bag so far (0 before it exists)."""
    from vibsep_ros import interface
    from vibsep_ros.bag.writer import read_metadata_file

    if not (bag / 'metadata.yaml').is_file():
        return 0
    try:
        topics = read_metadata_file(bag)['topics_with_message_count']
    except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError):  # mid-rewrite
        return 0
    pose_topic = interface.resolve(namespace, interface.FRAME_POSE)
    return sum(t['message_count'] for t in topics if t['topic_metadata']['name'] == pose_topic)


def pose_stamp_ns(cdr: bytes) -> int:
    """Header stamp of a CDR-serialized geometry_msgs/PoseStamped (after the 4-byte header)."""
    sec, nanosec = struct.unpack_from('<iI', cdr, 4)
    return sec * 1_000_000_000 + nanosec


def read_bag(bag: Path, namespace: str):
    """Pose ``(stamp ns, receive ns)`` and the simulator's reports ``(receive ns, values)``."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from vibsep_ros import interface
    from vibsep_ros.bag.reader import bag_files, iter_messages

    pose_topic = interface.resolve(namespace, interface.FRAME_POSE)
    simulator = interface.resolve(namespace, interface.SIMULATOR_NODE)
    stamps, reports = [], []
    for topic, log_time, data in iter_messages(bag_files(bag), [pose_topic, interface.DIAGNOSTICS]):
        if topic == pose_topic:
            stamps.append((pose_stamp_ns(data), log_time))
            continue
        for status in deserialize_message(bytes(data), DiagnosticArray).status:
            if status.name == simulator:
                reports.append((log_time, {kv.key: kv.value for kv in status.values}))
    return stamps, reports


def publication_span_s(bag: Path, namespace: str) -> float:
    """Seconds between the first and last pose of the bag by the simulator's clock as it
    published them (MCAP ``publish_time``: the DDS source timestamp the logger records).

    Receive times would not do: poses sent before the logger's reader had matched the
    simulator's writer come as reliable repairs in a burst, received later than sent, and
    each second the matching took on this machine adds 200 poses to a span that lacks it.
    """
    from mcap.reader import make_reader

    from vibsep_ros import interface
    from vibsep_ros.bag.reader import bag_files

    topic = interface.resolve(namespace, interface.FRAME_POSE)
    times = []
    for path in bag_files(bag):
        with open(path, 'rb') as stream:
            times += [message.publish_time
                      for _, _, message in make_reader(stream).iter_messages(topics=[topic])]
    return (max(times) - min(times)) * 1e-9


def achieved_rtf(poses: list[tuple[int, int]], window_ns: int = 10_000_000_000) -> float:
    """Simulation time over wall time of ``(stamp ns, receive ns)`` poses.

    A pose is received a tick phase plus a delivery latency after its simulation instant; the
    pose of smallest lag in the first and in the last 10 s is a prompt delivery, so simulation
    time over receive time between those two is the real-time factor -- unmoved by single
    late deliveries on a loaded machine.

    A pose stamped 0 is left out: it is the simulator's initial state, published as it starts,
    while its schedule begins at its first tick, some 20-50 ms later. Taken as the prompt pose
    of the first window it made a 60 s run with a core kept busy read 0.9994 (0.999998
    without it; a constant lag of 31 ms against it throughout, no overrun).
    """
    poses = [pose for pose in poses if pose[0] != 0]
    first_stamp, last_stamp = poses[0][0], poses[-1][0]
    start = min((p for p in poses if p[0] < first_stamp + window_ns), key=lambda p: p[1] - p[0])
    end = min((p for p in poses if p[0] > last_stamp - window_ns), key=lambda p: p[1] - p[0])
    return (end[0] - start[0]) / (end[1] - start[1])


def loss_check(summary: dict, best_effort: set) -> tuple[str, bool]:
    """``(figure text, passed)`` of the losses in a ``bag_summary.yaml``.

    Reliable topics must lose nothing, by sequence gaps or against their publishers' counters;
    a best-effort topic's losses (``/clock``, by ROS convention) are printed, not failed, by
    either count.
    """
    def named(counts):
        return ', '.join(f'{t} {n}' for t, n in counts.items()) or 'none'

    topics = summary['topics']
    lost = {t: v['lost'] for t, v in topics.items() if v['lost'] and t not in best_effort}
    gaps = {t: v['publisher_counter_gap'] for t, v in topics.items()
            if v.get('publisher_counter_gap') and t not in best_effort}
    best_effort_lost = {t: max(v['lost'], v.get('publisher_counter_gap', 0))
                        for t, v in topics.items() if t in best_effort
                        and (v['lost'] or v.get('publisher_counter_gap'))}
    text = (f"{sum(lost.values())} of {summary['messages']} ({named(lost)}), "
            f"{sum(gaps.values())} against the publishers' counters ({named(gaps)}), status "
            f"{summary['status']}; best effort lost: {named(best_effort_lost)}")
    return text, not lost and not gaps and summary['status'] == 'ok'


def checks(duration_s: float, out: Path, samples: dict, namespace: str = NAMESPACE):
    """``[(name, figure text, passed)]`` of a finished soak run in ``out``."""
    from vibsep_ros import interface
    from vibsep_ros.bag.writer import read_metadata_file

    results = []
    summary = yaml.safe_load((out / 'bag_summary.yaml').read_text())
    best_effort = {t['topic_metadata']['name'] for t in read_metadata_file(
        out / 'bag')['topics_with_message_count'] if any(
        q.get('reliability') == 'best_effort'
        for q in t['topic_metadata'].get('offered_qos_profiles') or [])}
    results.append(('lost messages, reliable topics (bag_summary.yaml)',
                    *loss_check(summary, best_effort)))
    poses, reports = read_bag(out / 'bag', namespace)
    if len(reports) < 2 or len(poses) < 2:
        return [*results, ('simulator reports and poses in the bag', 'too few', False)]
    (first_ns, first), (last_ns, last) = reports[0], reports[-1]
    key = interface.published_count_key(interface.FRAME_POSE)
    published = int(last[key]) - int(first[key])
    first_sim_ns, last_sim_ns = (round(float(r['sim_time_s']) * 1e9) for r in (first, last))
    recorded = sum(1 for stamp, _ in poses if first_sim_ns < stamp <= last_sim_ns)
    results.append(('poses published vs recorded (simulator counter)',
                    f'{published} published between its reports at {first_sim_ns * 1e-9:.3f} '
                    f'and {last_sim_ns * 1e-9:.3f} s, {recorded} of them in the bag',
                    recorded == published))
    rtf = achieved_rtf(poses)
    overruns = int(last['overruns'])
    results.append(('achieved real-time factor, overruns',
                    f'{rtf:.4f} over {(poses[-1][0] - poses[0][0]) * 1e-9:.0f} s of poses '
                    f'(simulator reports: {(last_sim_ns - first_sim_ns) / (last_ns - first_ns):.4f}'
                    f'), {overruns} overruns', abs(rtf - 1.0) < RTF_TOLERANCE and overruns == 0))
    span_s = publication_span_s(out / 'bag', namespace)
    for what, seconds, checked in (('recorded span', span_s, True),
                                   ('duration', duration_s, duration_s >= 300.0)):
        expected = STATE_RATE_HZ * seconds
        error = len(poses) / expected - 1.0
        results.append((f'pose count vs 200 x {what}' + ('' if checked else ' (not checked)'),
                        f'{len(poses)} vs {expected:.0f} ({error * 100:+.2f} %)',
                        abs(error) < POSE_COUNT_TOLERANCE or not checked))
    # Not before the diagnosis's first estimate: the sample times count from the recording's
    # start as this script saw it, a flush after the bag's first pose, so the window starts
    # after the estimate on either clock.
    start = max(rss_window_start(duration_s), first_estimate_s(out / 'bag', namespace) or 0.0)
    for name, series in samples.items():
        if len([1 for t, _, _ in series if t >= start]) < 2:
            results.append((f'RSS growth {name}', 'too few samples', False))
            continue
        growth = rss_growth(series, start)
        results.append((f'RSS growth {name} ({start:.0f} s to end)',
                        f'{growth * 100:+.2f} % (to {series[-1][1]:.1f} MiB)',
                        growth < RSS_GROWTH_LIMIT))
    return results


def run(duration_s: float, out: Path, domain_id: int, layout: Sequence[str] = ()) -> tuple[int, dict]:
    """Run the twin (``twin.sh`` with the layout flags ``layout``) for ``duration_s``;
    ``(exit code, {process: [(t s, RSS MiB, CPU %)]})``."""
    from vibsep_ros.supervisor import identity

    log_path = out / 'twin.log'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    with open(log_path, 'wb') as log:
        twin = subprocess.Popen(
            ['bash', str(REPO / 'launch_scripts' / 'twin.sh'), '--namespace', NAMESPACE,
             '--out', str(out), *layout], env=env, stdout=log,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    samples, last_cpu, pids = {}, {}, {}
    started = time.monotonic()
    next_sample = started
    recording_since = None
    try:
        while twin.poll() is None:
            if recording_since is None and recorded_poses(out / 'bag', NAMESPACE) > 0:
                recording_since = time.monotonic()
                print(f'soak: recording after {recording_since - started:.1f} s; running '
                      f'{duration_s:g} s from now', flush=True)
            elif recording_since is None and time.monotonic() - started > START_TIMEOUT_S:
                print(f'soak: nothing recorded within {START_TIMEOUT_S:g} s', file=sys.stderr)
                os.killpg(twin.pid, signal.SIGINT)
                twin.wait(timeout=60)
                return 1, samples
            elif recording_since is not None and time.monotonic() - recording_since >= duration_s:
                os.killpg(twin.pid, signal.SIGINT)  # Ctrl-C: the twin stops, exit 0
                twin.wait(timeout=120)
                break
            for start in identity.started(log_path.read_text()):
                pids.setdefault(start.name, start.pid)
            now = time.monotonic()
            if now >= next_sample:
                for name, pid in pids.items():
                    sample = sample_process(pid)
                    if sample is None:
                        continue
                    rss, cpu_s = sample
                    previous = last_cpu.get(name)
                    cpu_percent = (100 * (cpu_s - previous[1]) / (now - previous[0])
                                   if previous else float('nan'))
                    last_cpu[name] = (now, cpu_s)
                    # Sample times count from the start of recording (-1 before it).
                    since = now - recording_since if recording_since is not None else -1.0
                    samples.setdefault(name, []).append((since, rss, cpu_percent))
                    print(f'{now - started:6.0f} s  {name:<10} RSS {rss:7.1f} MiB  CPU '
                          f'{cpu_percent:5.1f} %', flush=True)
                next_sample += SAMPLE_PERIOD_S
            try:
                twin.wait(timeout=max(0.05, min(1.0, next_sample - time.monotonic())))
            except subprocess.TimeoutExpired:
                pass
    except KeyboardInterrupt:
        os.killpg(twin.pid, signal.SIGINT)
        twin.wait(timeout=60)
        raise
    return twin.returncode, samples


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='soak.sh', description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=600.0, metavar='S',
                        help='run length, s (default 600)')
    parser.add_argument('--out', type=Path, default=None, metavar='DIR',
                        help='run directory (default: a new temporary one)')
    parser.add_argument('--domain', type=int, default=100 + os.getpid() % 100,
                        help='DDS domain of the soak twin')
    parser.add_argument('--process-per-node', action='store_true',
                        help='run each node in a process of its own (RSS and CPU per node)')
    args = parser.parse_args(argv)
    if not args.duration >= 30.0:
        parser.error(f'--duration: must be >= 30 s (got {args.duration:g})')
    out = args.out or Path(tempfile.mkdtemp(prefix='vibsep_soak_'))
    out.mkdir(parents=True, exist_ok=True)
    print(f'soak: {args.duration:g} s of the full twin in {out} on {cpu_model()}', flush=True)
    code, samples = run(args.duration, out, args.domain,
                        ('--process-per-node',) if args.process_per_node else ())
    if code != 0:
        print(f'soak: twin exited with code {code}; see {out / "twin.log"}', file=sys.stderr)
        return 1
    print('\nsoak: mean CPU per process: ' + ', '.join(
        f'{name} {sum(c for _, _, c in s[1:]) / max(1, len(s) - 1):.1f} %'
        for name, s in samples.items()))
    results = checks(args.duration, out, samples)
    for name, figure, passed in results:
        print(f'{"PASS" if passed else "FAIL"}  {name}: {figure}')
    failed = [name for name, _, passed in results if not passed]
    print(f'soak: {"all checks passed" if not failed else f"{len(failed)} checks failed"}')
    return 0 if not failed else 1


if __name__ == '__main__':
    sys.exit(main())
