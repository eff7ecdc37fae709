"""``vibsep diagnose BAG``: which spring is weakening, which exciter is off (no rclpy needed).

Estimates each leaf spring's stiffness, each shaft's unbalance and the material on the deck
relative to the nominal machine (``--config`` / ``--set``) from the last ``--window`` s of the four
``sensors/corner_<i>/imu`` topics of a bag (and ``shafts/joint_states`` when recorded, as the
phase reference), with standard deviations and findings in words
(:mod:`vibsep_core.diagnosis`); the live ``diagnosis`` node runs the same code.

``vibsep diagnose REC --channels MAP`` does the same for a plant's CSV or WAV recording read
through its channel map, the sensors at the map's positions: a tachometer pulse of shaft 1 is
the speed and phase reference, its angle at the pulse unknown (the fit estimates the overall
phase, so the pulses' interpolation bias of a few mrad does not enter); without one (or with an
rpm channel) the speed and phase come from the signals. A bag imported from such a recording needs
no flag: its joint states end at the last pulse, before the window's end, so the speed and phase
come from the signals.
"""

import argparse
import json
import math
import sys
from pathlib import Path

import yaml

from vibsep_core.channel_map import load_channel_map
from vibsep_core.diagnosis import MIN_WINDOW_S, NO_FAULT, Diagnosis
from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_core.params import Params, load_params, parse_assignment
from vibsep_ros.analysis.health import window_diagnosis
from vibsep_ros.bag.plant import read_plant_recording, recording_notes
from vibsep_ros.bag.reader import BagReadError
from vibsep_ros.bag.sensor_data import read_sensor_recording

#: What the report says of a recording's phase reference (JSON ``recording.phase``).
PHASE_NOTES = {'pulses': 'speed and phase from the tachometer pulses, the angle at the pulse estimated by the fit',
               'signals': 'speed and phase from the signals (no tachometer pulse in the map)'}


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``vibsep diagnose``."""
    parser = argparse.ArgumentParser(prog='vibsep diagnose', description=__doc__.splitlines()[0])
    parser.add_argument('bag', metavar='BAG', help='rosbag2 directory or one .mcap file; with --channels a CSV '
                        'or WAV recording')
    parser.add_argument('--channels', metavar='MAP', default=None,
                        help='channel map (YAML) of a CSV or WAV recording: BAG is then that recording')
    parser.add_argument('--no-joint-states', dest='use_joint_states', action='store_false',
                        help='ignore shafts/joint_states: the speed and phase from the signals')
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


def _check_window(window_s: float) -> None:
    if not (math.isfinite(window_s) and window_s >= MIN_WINDOW_S):
        raise ValueError(f'--window: must be >= {MIN_WINDOW_S:g} s of steady running (got {window_s:g})')


def bag_diagnosis(bag: str | Path, params: Params, *, window_s: float = MIN_WINDOW_S,
                  namespace: str | None = None, use_joint_states: bool = True) -> Diagnosis:
    """The diagnosis of the last ``window_s`` of a bag against the nominal ``params``."""
    _check_window(window_s)
    recording = read_sensor_recording(bag, namespace=namespace)
    return window_diagnosis(recording.stamps, recording.accelerations, params,
                            shaft=recording.shaft if use_joint_states else None, window_s=window_s)


def recording_diagnosis(path: str | Path, channel_map: str | Path, params: Params, *,
                        window_s: float = MIN_WINDOW_S) -> tuple[Diagnosis, list[str], str]:
    """The diagnosis of the last ``window_s`` of a CSV or WAV recording: the phase from its
    tachometer pulses (offset estimated) or else the signals, the sensors where the channel map
    puts them (default the spring points).

    Returns
    -------
    diagnosis : vibsep_core.diagnosis.Diagnosis
    notes : list of str
        The clipped channels and orientation warnings of the recording.
    phase : str
        ``'pulses'`` (the speed channel's pulses) or ``'signals'``: the phase reference.
    """
    _check_window(window_s)
    channels = load_channel_map(channel_map)
    recording, sensors = read_plant_recording(path, channels, last_s=window_s + 1.0)
    pulses = recording.shaft is not None and recording.shaft.kind == 'pulse'
    return (window_diagnosis(sensors.stamps, sensors.accelerations, params, shaft=sensors.shaft if pulses else None,
                             window_s=window_s, positions=channels.sensor_positions(params),
                             phase_offset_known=False),
            recording_notes(recording), 'pulses' if pulses else 'signals')


def format_report(result: Diagnosis) -> str:
    """The estimates with their standard deviations, then the findings."""
    lines = [f'speed {result.speed_rad_s:.4f} rad/s ({result.speed_rad_s * 30 / math.pi:.2f} rpm), '
             f'relative residual {result.residual:.2e} (reduced chi-square {result.chi_square:.3g})']
    for i, (value, std) in enumerate(zip(result.spring_stiffness_factors, result.spring_stiffness_factors_std,
                                         strict=True)):
        lines.append(f'spring {i + 1} stiffness factor  {value:.4f} \u00b1 {std:.4f}')
    for j, (value, std) in enumerate(zip(result.unbalance_factors, result.unbalance_factors_std, strict=True)):
        lines.append(f'shaft {j + 1} unbalance factor   {value:.4f} \u00b1 {std:.4f}')
    lines.append(f'material on the deck        {result.material_mass_kg:.3f} \u00b1 '
                 f'{result.material_mass_kg_std:.3f} kg (correlation with the unbalances '
                 f'{result.material_unbalance_correlation:.3f})')
    if result.phase_difference_std > 0:
        lines.append(f'exciters\' phase difference {result.phase_difference_rad:.4f} \u00b1 '
                     f'{result.phase_difference_std:.4f} rad')
    lines.append('findings:' if result.findings != (NO_FAULT,) else 'findings: none')
    lines += [f'  - {finding}' for finding in result.findings]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (:data:`vibsep_core.exit_codes.EXIT_USAGE` for a bad argument,
    an unusable bag or unsteady data)."""
    args = build_parser().parse_args(argv)
    try:
        params = load_params(args.config, dict(parse_assignment(text) for text in args.assignments))
        notes: list[str] | None = None
        phase = 'signals'
        if args.channels is None:
            result = bag_diagnosis(args.bag, params, window_s=args.window, namespace=args.namespace,
                                   use_joint_states=args.use_joint_states)
        else:
            if args.namespace is not None:
                raise ValueError('--namespace: a recording read through --channels has one machine')
            result, notes, phase = recording_diagnosis(args.bag, args.channels, params, window_s=args.window)
    except (BagReadError, ValueError, OSError, yaml.YAMLError) as error:
        print(f'vibsep diagnose: {error}'.replace('\n', ' '), file=sys.stderr)
        return EXIT_USAGE
    if args.json:
        output = result.as_dict()
        if notes is not None:
            output['recording'] = {'path': str(args.bag), 'phase': phase, 'notes': notes}
        print(json.dumps(output, ensure_ascii=False))
    else:
        print(format_report(result))
        if notes is not None:
            print(f'note: {PHASE_NOTES[phase]}')
            for note in notes:
                print(f'note: {note}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
