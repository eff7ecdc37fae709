"""Benchmark of the Rerun visualizer: CPU at the twin's rates, printed as figures and ratios.

The load of ``bench_logger.py`` (the twin's topics with messages of the twin's sizes at the
default rates, stamps on each stream's grid) is received, one at a time, by two processes: a
plain subscriber that only counts the serialized messages (the peer), and the visualizer
writing its ``.rrd`` (file sink): with the node's defaults (one file, 0.25 s batches), with
the twin's ``config/twin.yaml`` (larger batches, ``.rrd`` segments) and, unless
``--only-default``, drawing the 3D scene at every sample (``scene_period:=0``). Figures: CPU of
one core (from /proc), the ratio to the counting subscriber, the size of the recording per
minute, and each receiver's RSS growth over the window as the soak measures it (from minute 2,
or two thirds of a window shorter than 6 min; sampled every 10 s).

    python launch_scripts/bench/bench_visualizer.py [--window S] [--only-default]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
import yaml
from bench_logger import COUNTER, DOMAIN_ID, NAMESPACE, LoadPublisher, cpu_seconds

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py, soak.py
from machine import cpu_model
from soak import SAMPLE_PERIOD_S, rss_growth, rss_window_start, sample_process

from vibsep_ros import interface

# The twin's parameter file (twin.sh passes it to every node).
TWIN_YAML = Path(__file__).resolve().parents[2] / 'ros_ws/src/vibsep_ros/config/twin.yaml'
SHOWN = {interface.resolve(NAMESPACE, t)
         for t in (interface.FRAME_POSE, interface.JOINT_STATES, interface.SIFTING_POINTS)}


def wait_for_subscribers(load: LoadPublisher, topics, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while any(p.get_subscription_count() < 1 for p, _, _ in load.streams
              if p.topic_name in topics):
        if time.monotonic() > deadline:
            raise RuntimeError('the receiving process did not subscribe to every topic')
        time.sleep(0.05)


def measure(load: LoadPublisher, label: str, argv, seconds: float, topics) -> dict:
    """Run one receiver process under the default load; returns CPU % and the process."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))
    process = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    samples = []  # (s since the load started, RSS MiB, CPU s)
    try:
        wait_for_subscribers(load, topics)
        cpu_start = cpu_seconds(process.pid)
        elapsed = 0.0
        while elapsed < seconds:
            elapsed += load.run(min(SAMPLE_PERIOD_S, seconds - elapsed), 1.0, label)
            samples.append((elapsed, *sample_process(process.pid)))
        cpu = cpu_seconds(process.pid) - cpu_start
    finally:
        process.send_signal(2)
        process.wait(timeout=60)
    start = rss_window_start(seconds)
    window = [rss for t, rss, _ in samples if t >= start]
    return {'cpu_percent': 100 * cpu / elapsed, 'elapsed': elapsed,
            'rss_growth': rss_growth(samples, start) if len(window) >= 2 else float('nan'),
            'rss_from': start, 'rss_mib': (window[0], window[-1]) if window else (0.0, 0.0)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--window', type=float, default=15.0, help='s per receiver')
    parser.add_argument('--only-default', action='store_true',
                        help='leave out the run drawing the 3D scene at every sample')
    args = parser.parse_args(argv)
    rclpy.init(domain_id=DOMAIN_ID)
    load = LoadPublisher()
    results = {}
    try:
        with tempfile.TemporaryDirectory() as workdir:
            counts = Path(workdir) / 'counter.yaml'
            results['counter'] = measure(
                load, 'counting subscriber', [sys.executable, '-c', COUNTER, NAMESPACE + '/',
                                              str(counts)], args.window, SHOWN)
            received = sum(yaml.safe_load(counts.read_text()).values())
            results['counter']['per_s'] = received / results['counter']['elapsed']
            twin = yaml.safe_load(TWIN_YAML.read_text())['/**/visualizer']['ros__parameters']
            runs = [('visualizer', []),
                    (f'visualizer as twin.yaml sets it ({twin["batch_period"]:g} s batches, '
                     f'{twin["segment_duration"]:g} s .rrd segments)',
                     ['--params-file', str(TWIN_YAML)])]
            if not args.only_default:
                runs.append(('visualizer, 3D at every sample', ['-p', 'scene_period:=0.0']))
            for label, extra in runs:
                output = Path(workdir) / f'{len(results)}.rrd'
                command = [sys.executable, '-m', 'vibsep_ros.nodes.visualizer', '--ros-args', *extra,
                           '-p', f'output:={output}', '-p', f'record_namespace:={NAMESPACE}']
                results[label] = measure(load, label, command, args.window, SHOWN)
                # One file, or the segments <stem>_0000.rrd ... (none deleted in a window).
                written = [output] if output.exists() else \
                    list(output.parent.glob(f'{output.stem}_*.rrd'))
                results[label]['mb_per_min'] = \
                    sum(f.stat().st_size for f in written) / 1e6 / results[label]['elapsed'] * 60
    finally:
        load.destroy_node()
        rclpy.try_shutdown()
    counter = results.pop('counter')
    print(f'visualizer benchmark on {cpu_model()} (CPU in % of one core, from /proc), '
          f'twin topics at default rates ({counter["per_s"]:.0f} msg/s to the counting '
          f'subscriber, all topics)')
    print(f'  counting subscriber: CPU {counter["cpu_percent"]:.1f} %')
    for label, figures in results.items():
        first, last = figures['rss_mib']
        print(f'  {label}: CPU {figures["cpu_percent"]:.1f} % (ratio to the counting '
              f'subscriber {figures["cpu_percent"] / max(counter["cpu_percent"], 1e-9):.2f}), '
              f'.rrd {figures["mb_per_min"]:.1f} MB/min, RSS {100 * figures["rss_growth"]:+.2f} % '
              f'from {figures["rss_from"]:.0f} s to the end ({first:.1f} -> {last:.1f} MiB)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
