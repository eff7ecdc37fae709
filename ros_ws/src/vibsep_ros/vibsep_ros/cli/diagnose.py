"""``vibsep diagnose BAG``: which spring is weakening, which exciter is off (no rclpy needed).

Estimates each leaf spring's stiffness and each shaft's unbalance relative to the nominal
machine (``--config`` / ``--set``) from the last ``--window`` s of the four
``sensors/corner_<i>/imu`` topics of a bag (and ``shafts/joint_states`` when recorded, as the
phase reference), with standard deviations and findings in words
(:mod:`vibsep_core.diagnosis`); the live ``diagnosis`` node runs the same code.
"""

import argparse
import json
import math
import sys
from pathlib import Path

import yaml

from vibsep_core.diagnosis import MIN_WINDOW_S, NO_FAULT, Diagnosis
from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_core.params import Params, load_params, parse_assignment
from vibsep_ros.analysis.health import window_diagnosis
from vibsep_ros.bag.reader import BagReadError
from vibsep_ros.bag.sensor_data import read_sensor_recording


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``vibsep diagnose``."""
    parser = argparse.ArgumentParser(prog='vibsep diagnose', description=__doc__.splitlines()[0])
    parser.add_argument('bag', metavar='BAG', help='rosbag2 directory or one .mcap file')
    parser.add_argument('--config', metavar='FILE', default=None,
                        help='YAML parameter file of the nominal machine (default: the shipped one)')
    parser.add_argument('--set', dest='assignments', action='append', default=[], metavar='KEY=VALUE',
                        help='override a nominal parameter (SI; vectors as a,b,c); repeatable')
    parser.add_argument('--window', type=float, default=MIN_WINDOW_S, metavar='S',
                        help=f'steady window at the end of the bag, s (default and least {MIN_WINDOW_S:g})')
    parser.add_argument('--namespace', default=None, metavar='NS',
                        help='whose sensors, when the bag holds several machines')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    return parser


def bag_diagnosis(bag: str | Path, params: Params, *, window_s: float = MIN_WINDOW_S,
                  namespace: str | None = None) -> Diagnosis:
    """The diagnosis of the last ``window_s`` of a bag against the nominal ``params``."""
    if not (math.isfinite(window_s) and window_s >= MIN_WINDOW_S):
        raise ValueError(f'--window: must be >= {MIN_WINDOW_S:g} s of steady running (got {window_s:g})')
    recording = read_sensor_recording(bag, namespace=namespace)
    return window_diagnosis(recording.stamps, recording.accelerations, params, shaft=recording.shaft,
                            window_s=window_s)


def format_report(result: Diagnosis) -> str:
    """The estimates with their standard deviations, then the findings."""
    lines = [f'speed {result.speed_rad_s:.4f} rad/s ({result.speed_rad_s * 30 / math.pi:.2f} rpm), '
             f'relative residual {result.residual:.2e}']
    for i, (value, std) in enumerate(zip(result.spring_stiffness_factors, result.spring_stiffness_factors_std,
                                         strict=True)):
        lines.append(f'spring {i + 1} stiffness factor  {value:.4f} \u00b1 {std:.4f}')
    for j, (value, std) in enumerate(zip(result.unbalance_factors, result.unbalance_factors_std, strict=True)):
        lines.append(f'shaft {j + 1} unbalance factor   {value:.4f} \u00b1 {std:.4f}')
    lines.append('findings:' if result.findings != (NO_FAULT,) else 'findings: none')
    lines += [f'  - {finding}' for finding in result.findings]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (:data:`vibsep_core.exit_codes.EXIT_USAGE` for a bad argument,
    an unusable bag or unsteady data)."""
    args = build_parser().parse_args(argv)
    try:
        params = load_params(args.config, dict(parse_assignment(text) for text in args.assignments))
        result = bag_diagnosis(args.bag, params, window_s=args.window, namespace=args.namespace)
    except (BagReadError, ValueError, OSError, yaml.YAMLError) as error:
        print(f'vibsep diagnose: {error}'.replace('\n', ' '), file=sys.stderr)
        return EXIT_USAGE
    print(json.dumps(result.as_dict(), ensure_ascii=False) if args.json else format_report(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
