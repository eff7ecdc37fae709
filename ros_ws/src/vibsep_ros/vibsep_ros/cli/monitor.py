"""``vibsep monitor BAG``: the operating figures of a recorded machine (no rclpy needed).

Stroke, g-level, working angle, lateral motion and rectilinearity per ``sensors/<name>/imu``
over the last window of the bag (or the window ending at ``--at``), the shaft speed, and the
spread of each figure across the sensors: what the live ``monitor`` node publishes on
``monitor/metrics``, from the same samples by the same code.

``vibsep monitor REC --channels MAP`` does the same for a plant's CSV or WAV recording read
through its channel map (:mod:`vibsep_ros.bag.plant`): the speed channel is the phase reference
as joint states are for a bag; without one, the speed comes from the signals. With ``--every S``
it summarises a long recording or bag, one window every ``S`` s read in one pass (hours never held
in memory), as a table (text, ``--json`` lines, ``--csv FILE``) and a trend plot (``--plot FILE.svg``).
Clipped channels and sensors whose static reading is not gravity on +Z are flagged.

``--config FILE`` names the machine's parameter file: its ``spec:`` section
(:mod:`vibsep_core.spec`) adds each figure's deviation from the specification in percent and its
level, and its machine gives the working angle the exciters' phase implies. A bag of a
self-synchronised machine (both shafts in ``shafts/joint_states``) also gives the exciters' phase
difference, its drift and the shaft speeds (:mod:`vibsep_ros.analysis.exciters`), as the monitor
node publishes them.
"""

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

from vibsep_core import spec
from vibsep_core.channel_map import load_channel_map
from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_core.figures import DEFAULT_HARMONICS, DEFAULT_WINDOW_S, FIGURE_KEYS
from vibsep_core.params import load_params
from vibsep_core.recordings import Recording, iter_windows
from vibsep_ros.analysis.exciters import (
    PHASE_DRIFT_WARN_RAD_S,
    ImpliedStroke,
    exciter_phase,
    phase_values,
)
from vibsep_ros.analysis.figures import (
    ShaftSeries,
    WindowFigures,
    spec_deviations,
    window_figures,
    worst_deviation,
)
from vibsep_ros.bag.plant import read_plant_recording, recording_notes, sensor_recording
from vibsep_ros.bag.reader import BagReadError
from vibsep_ros.bag.sensor_data import SensorRecording, read_sensor_recording
from vibsep_ros.bag.windows import iter_bag_windows
from vibsep_ros.cli import trend

_COLUMN = 18


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``vibsep monitor``."""
    parser = argparse.ArgumentParser(prog='vibsep monitor', description=__doc__.splitlines()[0])
    parser.add_argument('bag', metavar='BAG', help='rosbag2 directory or one .mcap file; with --channels a CSV '
                        'or WAV recording')
    parser.add_argument('--channels', metavar='MAP', default=None,
                        help='channel map (YAML) of a CSV or WAV recording: BAG is then that recording')
    parser.add_argument('--every', type=float, default=None, metavar='S',
                        help='the figures of one window every S s of the bag or recording, one row each')
    parser.add_argument('--csv', metavar='FILE', default=None, help='with --every: also write the rows as CSV')
    parser.add_argument('--plot', metavar='FILE', default=None,
                        help='with --every: write a trend plot of the figures (SVG)')
    parser.add_argument('--json', action='store_true', help='print one JSON object (with --every: one a line)')
    parser.add_argument('--config', metavar='FILE', default=None,
                        help="the machine's parameter YAML: its spec: section gives each figure's deviation "
                             "from the specification; its machine the working angle of the exciters' phase")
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
    if args.channels is not None and args.namespace is not None:
        raise ValueError('--namespace: a recording read through --channels has one machine')
    if args.every is not None:
        if not (math.isfinite(args.every) and args.every > 0):
            raise ValueError(f'--every: must be > 0 s (got {args.every:g})')
        if args.at is not None:
            raise ValueError('--at: not with --every (every window of the recording is given)')
    elif args.csv is not None or args.plot is not None:
        raise ValueError(f'--{"csv" if args.csv is not None else "plot"}: needs --every S')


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


def recording_figures(path: str | Path, channel_map: str | Path, *, window_s: float = DEFAULT_WINDOW_S,
                      at_s: float | None = None, harmonics: int = DEFAULT_HARMONICS,
                      use_joint_states: bool = True) -> tuple[Recording, SensorRecording, WindowFigures]:
    """Figures of the last window of a CSV or WAV recording (or the one ending at ``at_s``).

    The last ``window_s + 1`` s are read (a second more, so that a time column's jitter in the
    rate never leaves the window a sample short) and passed, as the bag path's arrays, to the
    same :func:`window_figures`: the speed channel is the phase reference where it covers the
    window, as joint states are for a bag.

    Returns
    -------
    recording : vibsep_core.recordings.Recording
    sensors : vibsep_ros.bag.sensor_data.SensorRecording
    result : vibsep_ros.analysis.figures.WindowFigures

    Raises
    ------
    vibsep_core.channel_map.RecordingError
        A bad map or file (one line).
    """
    recording, sensors = read_plant_recording(path, channel_map, last_s=window_s + 1.0, end_s=at_s,
                                              harmonics=harmonics)
    end_ns = None if at_s is None else round(at_s * 1e9)
    return recording, sensors, window_figures(sensors.stamps, sensors.accelerations, window_s=window_s,
                                              harmonics=harmonics, end_ns=end_ns,
                                              shaft=sensors.shaft if use_joint_states else None)


@dataclasses.dataclass(frozen=True)
class Machine:
    """What ``--config`` gives: the specification (None without one) and the machine's stroke
    for a phase difference."""

    spec: spec.Spec | None
    implied: ImpliedStroke

    @classmethod
    def load(cls, path: str | None) -> 'Machine':
        """From a parameter file (None: the shipped defaults, no specification).

        Raises
        ------
        ValueError
            ``--config: <field>: <rule>`` for a bad file or entry.
        """
        try:
            return cls(spec=spec.load_spec(path), implied=ImpliedStroke(load_params(path)))
        except ValueError as error:
            raise ValueError(f'--config: {error}') from None


@dataclasses.dataclass(frozen=True)
class Extras:
    """The figures of a window against the specification, and the exciters' phase over it.

    Attributes
    ----------
    deviations : dict or None
        Sensor -> figure -> :class:`vibsep_core.spec.Deviation`; None without a specification.
    exciters : dict or None
        :func:`vibsep_ros.analysis.exciters.phase_values` and ``message``; None for a geared
        machine or without shaft 2 in the joint states.
    """

    deviations: dict[str, dict[str, spec.Deviation]] | None
    exciters: dict[str, Any] | None


def extras(machine: Machine, result: WindowFigures, shaft: ShaftSeries | None, window_s: float) -> Extras:
    """The :class:`Extras` of one window's figures (``shaft``: its joint states, or None)."""
    deviations = None if machine.spec is None else spec_deviations(machine.spec, result.figures)
    phase = None if shaft is None else exciter_phase(shaft, window_s, result.end_ns)
    exciters = None
    if phase is not None:
        exciters = {**phase_values(phase, machine.implied), 'message': phase.status(PHASE_DRIFT_WARN_RAD_S)[1]}
    return Extras(deviations=deviations, exciters=exciters)


def _number(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def extras_json(found: Extras) -> dict[str, Any]:
    """``spec`` (per sensor and figure ``value``, ``nominal``, ``deviation``, ``deviation_pct``,
    ``level``; the worst ``level`` and its ``reason``) and ``exciters`` (the ``monitor/metrics``
    keys), each only when there is one; undefined numbers are null."""
    output: dict[str, Any] = {}
    if found.deviations is not None:
        worst = worst_deviation(found.deviations)
        output['spec'] = {
            'sensors': {name: {key: {'value': _number(item.value), 'nominal': item.nominal,
                                     'deviation': _number(item.deviation),
                                     'deviation_pct': _number(item.deviation_pct), 'level': item.level.name}
                               for key, item in items.items()} for name, items in found.deviations.items()},
            'level': spec.Level.OK.name if worst is None else worst.level.name,
            'reason': None if worst is None or worst.level == spec.Level.OK else worst.reason}
    if found.exciters is not None:
        output['exciters'] = {key: _number(value) for key, value in found.exciters.items()}
    return output


def as_json(result: WindowFigures, found: Extras | None = None) -> dict[str, Any]:
    """The JSON form: the figures, and under ``window`` where the window lies and its phase
    reference (the ``monitor/metrics`` keys ``window_end_ns``, ``samples``, ``rate_hz``,
    ``speed_source``); with ``found`` its :func:`extras_json`."""
    return {**result.figures.as_dict(),
            'window': {'end_ns': result.end_ns, 'samples': result.samples, 'rate_hz': result.rate,
                       'speed_source': result.speed_source},
            **({} if found is None else extras_json(found))}


def format_extras(found: Extras) -> list[str]:
    """Text lines of the deviations (one row per sensor: each specified figure's deviation in
    percent and its level) and of the exciters' phase."""
    lines = []
    if found.deviations:
        keys = list(next(iter(found.deviations.values())))
        lines.append('against the specification: deviation from nominal, % (level)')
        lines.append(f'{"sensor":<12}' + ''.join(f'{key:<{_COLUMN}}' for key in keys))
        for name, items in found.deviations.items():
            cells = [f'{item.deviation_pct:+.2f} ({item.level.name})' if math.isfinite(item.deviation_pct)
                     else f'{item.deviation:+.4g} ({item.level.name})' for item in items.values()]
            lines.append(f'{name:<12}' + ''.join(f'{cell:<{_COLUMN}}' for cell in cells))
        worst = worst_deviation(found.deviations)
        if worst is not None and worst.level > spec.Level.OK:
            lines.append(f'{worst.level.name}: {worst.reason}')
    if found.exciters is not None:
        values = found.exciters
        implied = (f'; implied working angle {values["implied_working_angle_deg"]:.2f} deg, stroke '
                   f'{values["implied_stroke_mm"]:.4f} mm' if math.isfinite(values['implied_working_angle_deg'])
                   else '')
        lines.append(f'{"OK" if values["locked"] else "WARN"}: {values["message"]}{implied}')
    return lines


def _cell(value: float) -> str:
    return f'{value:<{_COLUMN}.4f}' if math.isfinite(value) else f'{"-":<{_COLUMN}}'


def _speed_source(speed_source: str, source: str | None) -> str:
    # A recording's phase reference is its speed channel (the JSON keeps the bag's word).
    return 'the speed channel' if source is not None and speed_source == 'shafts/joint_states' else speed_source


def format_table(recording: SensorRecording, result: WindowFigures, *, source: str | None = None) -> str:
    """The figures as a text table, one row per sensor and one of spreads (``source``: what the
    first line names instead of the bag's namespace, e.g. a recording's path)."""
    machine = result.figures
    lines = [f'{source or recording.namespace or "/"}: {result.samples / result.rate:.3f} s window ending at '
             f't = {result.end_ns * 1e-9:.3f} s, {result.rate:.6g} Hz, speed {machine.speed_rpm:.2f} rpm '
             f'(from {_speed_source(result.speed_source, source)})',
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
        machine = Machine.load(args.config)
        if args.every is not None:
            return summarise(args, machine)
        notes: list[str] | None = None
        if args.channels is None:
            recording, result = bag_figures(args.bag, window_s=args.window, at_s=args.at,
                                            namespace=args.namespace, harmonics=args.harmonics,
                                            use_joint_states=args.use_joint_states)
        else:
            plant, recording, result = recording_figures(args.bag, args.channels, window_s=args.window,
                                                         at_s=args.at, harmonics=args.harmonics,
                                                         use_joint_states=args.use_joint_states)
            notes = recording_notes(plant)
        found = extras(machine, result, recording.shaft if args.use_joint_states else None, args.window)
    except (BagReadError, ValueError, OSError, yaml.YAMLError) as error:
        print(f'vibsep monitor: {error}'.replace('\n', ' '), file=sys.stderr)
        return EXIT_USAGE
    if args.json:
        output = as_json(result, found)
        if notes is not None:
            output['recording'] = {'path': str(args.bag), 'notes': notes}
        print(json.dumps(output))
    else:
        print(format_table(recording, result, source=None if notes is None else str(args.bag)))
        for line in format_extras(found):
            print(line)
        for note in notes or []:
            print(f'note: {note}')
    return 0


@dataclasses.dataclass(frozen=True)
class _Window:
    """One window of a long recording or bag, as the summary takes it."""

    end_ns: int
    names: tuple[str, ...]
    sensors: SensorRecording
    clipped: list[str]  # channels newly clipped in it
    notes: list[str]  # printed before the first row


def _recording_windows(args: argparse.Namespace) -> Iterator[_Window]:
    channel_map = load_channel_map(args.channels)
    clipped_before: dict[Any, int] = {}
    for window in iter_windows(args.bag, channel_map, args.every, args.window, harmonics=args.harmonics):
        clipped = [clip.describe() for clip in window.clipped if clip.samples > clipped_before.get(clip.key, 0)]
        clipped_before = {clip.key: clip.samples for clip in window.clipped}
        yield _Window(int(window.stamps_ns[-1]), window.names, sensor_recording(window), clipped,
                      list(window.orientation_warnings()))


def _bag_windows(args: argparse.Namespace) -> Iterator[_Window]:
    for window in iter_bag_windows(args.bag, args.every, args.window, namespace=args.namespace):
        yield _Window(window.end_ns, tuple(window.recording.sensors), window.recording, [], [])


def summarise(args: argparse.Namespace, machine: Machine) -> int:
    """``--every S``: one row of figures per window of the recording or bag, read in one pass.

    A window that gives no figures (the machine stopped, a clipped burst) is a row with its
    reason under ``error``, not the end of the summary. Rows are printed (and written to
    ``--csv``) as they come; the trend plot is drawn at the end from the rows alone.
    """
    windows = _bag_windows(args) if args.channels is None else _recording_windows(args)
    table = trend.TrendTable(() if machine.spec is None else machine.spec.keys)
    csv_file = None if args.csv is None else open(args.csv, 'w', newline='', encoding='utf-8')
    try:
        for count, window in enumerate(windows):
            sensors = window.sensors
            error = None
            result = None
            found = None
            try:
                result = window_figures(sensors.stamps, sensors.accelerations, window_s=args.window,
                                        harmonics=args.harmonics, end_ns=window.end_ns,
                                        shaft=sensors.shaft if args.use_joint_states else None)
                found = extras(machine, result, sensors.shaft if args.use_joint_states else None, args.window)
            except ValueError as failure:
                error = str(failure).replace('\n', ' ')
            row = table.add(window.end_ns, window.names, result, error, window.clipped,
                            None if found is None else found.deviations, None if found is None else found.exciters)
            if count == 0:
                if csv_file is not None:
                    csv_file.write(table.csv_header() + '\n')
                if not args.json:
                    print(table.text_header())
                    for note in window.notes:
                        print(f'note: {note}')
            if csv_file is not None:
                csv_file.write(table.csv_row(row) + '\n')
                csv_file.flush()
            print(json.dumps(table.json_row(row)) if args.json else table.text_row(row), flush=True)
    finally:
        if csv_file is not None:
            csv_file.close()
    if not table.rows:
        raise ValueError(f'{args.bag}: no whole window of --window {args.window:g} s in it')
    if args.plot is not None:
        trend.write_svg(table, args.plot, title=f'{args.bag}: {args.window:g} s windows every {args.every:g} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
