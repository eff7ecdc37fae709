"""``vibsep monitor BAG``: the operating figures of a recorded machine (no rclpy needed).

Stroke, g-level, working angle, lateral motion and rectilinearity per ``sensors/<name>/imu``
over the last window of the bag (or the window ending at ``--at``), the shaft speed, and the
spread of each figure across the sensors: what the live ``monitor`` node publishes on
``monitor/metrics``, from the same samples by the same code.
"""

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import yaml

from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_core.figures import DEFAULT_HARMONICS, DEFAULT_WINDOW_S, FIGURE_KEYS
from vibsep_ros.analysis.figures import WindowFigures, window_figures
from vibsep_ros.bag.reader import BagReadError
from vibsep_ros.bag.sensor_data import SensorRecording, read_sensor_recording

_COLUMN = 18


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``vibsep monitor``."""
    parser = argparse.ArgumentParser(prog='vibsep monitor', description=__doc__.splitlines()[0])
    parser.add_argument('bag', metavar='BAG', help='rosbag2 directory or one .mcap file')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--window', type=float, default=DEFAULT_WINDOW_S, metavar='S',
                        help='window length, s (default %(default)s; cut to whole revolutions)')
    parser.add_argument('--at', type=float, default=None, metavar='T',
                        help='end the window at the sample stamped T s (default: the end of the bag)')
    parser.add_argument('--namespace', default=None, metavar='NS',
                        help='whose sensors, when the bag holds several machines')
    parser.add_argument('--harmonics', type=int, default=DEFAULT_HARMONICS, metavar='N',
                        help='shaft orders fitted (default %(default)s)')
    parser.add_argument('--no-joint-states', dest='use_joint_states', action='store_false',
                        help="ignore shafts/joint_states: speed and phase from the signals' fundamental "
                             '(as the monitor node with use_joint_states false)')
    return parser


def _check(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.window) and args.window > 0):
        raise ValueError(f'--window: must be > 0 s (got {args.window:g})')
    if args.at is not None and not (math.isfinite(args.at) and args.at >= 0):
        raise ValueError(f'--at: must be a time >= 0 s (got {args.at:g})')
    if args.harmonics < 1:
        raise ValueError(f'--harmonics: must be >= 1 (got {args.harmonics})')


def bag_figures(bag: str | Path, *, window_s: float = DEFAULT_WINDOW_S, at_s: float | None = None,
                namespace: str | None = None, harmonics: int = DEFAULT_HARMONICS,
                use_joint_states: bool = True) -> tuple[SensorRecording, WindowFigures]:
    """Figures of the last window of a bag, and the recording they came from.

    With ``use_joint_states`` false the recorded joint states are ignored and the speed comes
    from the signals' fundamental.

    Returns
    -------
    recording : vibsep_ros.bag.sensor_data.SensorRecording
    result : vibsep_ros.analysis.figures.WindowFigures
    """
    end_ns = None if at_s is None else round(at_s * 1e9)
    recording = read_sensor_recording(bag, namespace=namespace)
    return recording, window_figures(recording.stamps, recording.accelerations, window_s=window_s,
                                     harmonics=harmonics, end_ns=end_ns,
                                     shaft=recording.shaft if use_joint_states else None)


def as_json(result: WindowFigures) -> dict[str, Any]:
    """The JSON form: the figures, and under ``window`` where the window lies and its phase
    reference (the ``monitor/metrics`` keys ``window_end_ns``, ``samples``, ``rate_hz``,
    ``speed_source``)."""
    return {**result.figures.as_dict(),
            'window': {'end_ns': result.end_ns, 'samples': result.samples, 'rate_hz': result.rate,
                       'speed_source': result.speed_source}}


def _cell(value: float) -> str:
    return f'{value:<{_COLUMN}.4f}' if math.isfinite(value) else f'{"-":<{_COLUMN}}'


def format_table(recording: SensorRecording, result: WindowFigures) -> str:
    """The figures as a text table, one row per sensor and one of spreads."""
    machine = result.figures
    lines = [f'{recording.namespace or "/"}: {result.samples / result.rate:.3f} s window ending at '
             f't = {result.end_ns * 1e-9:.3f} s, {result.rate:.6g} Hz, speed {machine.speed_rpm:.2f} rpm '
             f'(from {result.speed_source})',
             f'{"sensor":<12}' + ''.join(f'{key:<{_COLUMN}}' for key in FIGURE_KEYS)]
    for name, point in machine.sensors.items():
        lines.append(f'{name:<12}' + ''.join(_cell(getattr(point, key)) for key in FIGURE_KEYS))
    lines.append(f'{"spread":<12}' + ''.join(_cell(machine.spread[key]) for key in FIGURE_KEYS))
    lines.append('spread = (max - min) / mean over the sensors; range (max - min): ' + ', '.join(
        f'{key} {value:.4g}' for key, value in machine.range.items()))
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (:data:`vibsep_core.exit_codes.EXIT_USAGE` for a bad argument
    or an unreadable bag)."""
    args = build_parser().parse_args(argv)
    try:
        _check(args)
        recording, result = bag_figures(args.bag, window_s=args.window, at_s=args.at,
                                        namespace=args.namespace, harmonics=args.harmonics,
                                        use_joint_states=args.use_joint_states)
    except (BagReadError, ValueError, OSError, yaml.YAMLError) as error:
        print(f'vibsep monitor: {error}'.replace('\n', ' '), file=sys.stderr)
        return EXIT_USAGE
    print(json.dumps(as_json(result)) if args.json else format_table(recording, result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
