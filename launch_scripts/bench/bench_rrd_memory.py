"""Resident memory of the Rerun scene's file sink: what grows, per chunk, with and without segments.

The visualizer's scene (:class:`vibsep_ros.viz.scene.SeparatorScene`) is fed the twin's
messages in this one process, without ROS and as fast as it takes them: pose, joint states and
sifting points at 200 Hz of simulation time, the monitor's figures of four sensors at 1 Hz and
the springs' diagnosis every 10 s. Each configuration runs in a fresh process (allocator state
is per process) and prints the RSS growth over the window from minute 2 to the end of
simulation time (as the soak measures it), the chunks sent in that window and the RSS per
chunk, and, with segments, the lowest and highest RSS after minute 2 (the sawtooth), and the
process's threads (each blueprint the SDK builds keeps two).
Segments are cut by simulation time here (the node cuts by wall-clock time; at real time the
same). Rerun's allocator is mimalloc; ``MIMALLOC_PURGE_DELAY`` is set as the package sets it
(``vibsep_ros.viz``) unless the configuration says otherwise. With segments, the blueprint is
either sent again into every segment (as the visualizer did up to this change: rerun-sdk 0.41 keeps
~600 KiB of each blueprint built) or sent once and kept in ``bench.rbl`` (as it does now).

    python launch_scripts/bench/bench_rrd_memory.py [--duration 600] [--runs 3 4 5]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace as Message

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # launch_scripts/: machine.py, soak.py
from machine import cpu_model
from soak import PAGE_KB, rss_window_start

STATE_RATE_HZ = 200
SAMPLE_PERIOD_S = 10.0  # s of simulation time between two RSS samples
# (label, write_footer, batch_period s, segment s (0: one file), MIMALLOC_PURGE_DELAY or None,
# blueprint sent again into every segment)
RUNS = (
    ('one file, 0.25 s batches (node defaults)', True, 0.25, 0.0, None, False),
    ('one file, 0.25 s batches, no footer (fails rrd verify)', False, 0.25, 0.0, None, False),
    ('one file, 2 s batches', True, 2.0, 0.0, None, False),
    ('60 s segments, 2 s batches, mimalloc purge delay 1000 ms (its default)', True, 2.0, 60.0,
     '1000', False),
    ('60 s segments, 2 s batches, the blueprint sent again per segment (before)', True, 2.0,
     60.0, None, True),
    ('60 s segments, 2 s batches, the blueprint once and in bench.rbl (config/twin.yaml)', True,
     2.0, 60.0, None, False),
)


def rss_mib() -> float:
    """This process's resident memory, MiB (``/proc/self/statm``)."""
    return int(Path('/proc/self/statm').read_text().split()[1]) * PAGE_KB / 1024


def _header(nanoseconds: int) -> Message:
    return Message(stamp=Message(sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9))


def feed(footer: bool, batch_period: float, segment_s: float, resend_blueprint: bool,
         duration_s: float) -> dict:
    """Run the scene over ``duration_s`` of simulation time; RSS samples and chunks sent."""
    # Not the SDK directly: vibsep_ros.viz sets the allocator option before it loads it.
    import numpy as np

    from vibsep_core.params import load_params
    from vibsep_ros.interface import DEFAULT_SENSOR_NAMES
    from vibsep_ros.viz.scene import FIGURES, SeparatorScene, blueprint, spectrum_view_name
    from vibsep_ros.viz.sink import live_recording

    rng = np.random.default_rng(1)
    omega = 104.72  # rad/s, the twin's default speed
    samples, chunks = [], [0]
    with tempfile.TemporaryDirectory() as workdir:
        recording = live_recording('/bench')
        recording.save(Path(workdir) / 'bench_0000.rrd', write_footer=footer)
        send_columns = recording.send_columns

        def counted(*args, **kwargs):
            chunks[0] += 1
            return send_columns(*args, **kwargs)

        recording.send_columns = counted
        scene = SeparatorScene(
            recording, load_params(), batch_period=batch_period,
            blueprint_file=Path(workdir) / 'bench.rbl' if segment_s and not resend_blueprint
            else None)
        segment, steps_per_segment = 0, int(segment_s * STATE_RATE_HZ)
        for step in range(1, int(duration_s * STATE_RATE_HZ) + 1):
            nanoseconds = step * 1_000_000_000 // STATE_RATE_HZ
            t = nanoseconds * 1e-9
            header = _header(nanoseconds)
            scene.on_pose(Message(header=header, pose=Message(
                position=Message(x=1e-3 * np.sin(omega * t), y=2e-3 * np.cos(omega * t), z=0.0),
                orientation=Message(x=1e-3 * np.sin(omega * t), y=0.0, z=0.0, w=1.0))))
            scene.on_joint_states(Message(header=header, position=[omega * t], velocity=[omega],
                                          effort=[1.0]))
            scene.on_sifting_points(Message(header=header, poses=[
                Message(position=Message(x=0.1 * k, y=1e-3 * np.sin(omega * t), z=0.0))
                for k in range(5)]))
            if step % STATE_RATE_HZ == 0:
                scene.on_metrics(Message(header=header, status=[
                    Message(name=name, values=[Message(key=key, value=repr(rng.random()))
                                               for key in FIGURES])
                    for name in DEFAULT_SENSOR_NAMES]))
            if step % (10 * STATE_RATE_HZ) == 0:
                scene.on_health(Message(header=header, status=[
                    Message(name=f'spring_{k}', values=[
                        Message(key='factor', value='0.9'), Message(key='std', value='0.01'),
                        Message(key='observable', value='true')]) for k in range(1, 5)]))
            if steps_per_segment and step % steps_per_segment == 0:
                # As RrdSegments.next_segment and the visualizer do, the old segment deleted.
                scene.flush()
                recording.flush()
                segment += 1
                recording.save(Path(workdir) / f'bench_{segment:04d}.rrd', write_footer=footer)
                (Path(workdir) / f'bench_{segment - 1:04d}.rrd').unlink()
                scene.log_static()
                if resend_blueprint:
                    recording.send_blueprint(blueprint(spectrum_view_name(
                        scene.shown_coordinate, scene.spectrum_coordinate == 'auto')))
            if step % int(SAMPLE_PERIOD_S * STATE_RATE_HZ) == 0:
                recording.flush()
                samples.append((t, rss_mib(), chunks[0], len(os.listdir('/proc/self/task'))))
    return {'samples': samples}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=600.0, help='s of simulation time')
    parser.add_argument('--runs', type=int, nargs='+', choices=range(1, len(RUNS) + 1),
                        metavar='N', help='configurations to run, 1-based (default all): ' +
                        '; '.join(f'{n} {run[0]}' for n, run in enumerate(RUNS, 1)))
    parser.add_argument('--child', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        footer, batch_period, segment_s, resend = json.loads(args.child)
        print(json.dumps(feed(footer, batch_period, segment_s, resend, args.duration)))
        return 0
    start = rss_window_start(args.duration)
    print(f'Rerun file sink memory on {cpu_model()}: the scene fed {args.duration:g} s of the '
          f'twin\'s messages; RSS from {start:g} s of simulation time to the end')
    for number in args.runs or range(1, len(RUNS) + 1):
        label, footer, batch_period, segment_s, purge_delay, resend = RUNS[number - 1]
        env = dict(os.environ)
        if purge_delay is not None:
            env['MIMALLOC_PURGE_DELAY'] = purge_delay
        result = subprocess.run(
            [sys.executable, __file__, '--duration', str(args.duration),
             '--child', json.dumps([footer, batch_period, segment_s, resend])],
            env=env, capture_output=True, text=True, check=True)
        window = [s for s in json.loads(result.stdout)['samples'] if s[0] >= start]
        (_, first, chunks_first, threads_first), (_, last, chunks_last, threads_last) = \
            window[0], window[-1]
        rss = [s[1] for s in window]
        sent = chunks_last - chunks_first
        print(f'  {label}: RSS {first:.1f} -> {last:.1f} MiB ({100 * (last / first - 1):+.1f} %), '
              f'{sent} chunks ({(last - first) * 2**20 / max(sent, 1):.0f} B a chunk), '
              f'lowest {min(rss):.1f}, highest {max(rss):.1f} MiB, '
              f'threads {threads_first} -> {threads_last}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
