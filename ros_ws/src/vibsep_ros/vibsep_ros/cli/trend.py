"""The rows of ``vibsep monitor BAG --every S`` (or ``REC --channels MAP``) and their trend plot.

One row per window: its end, the shaft speed and where it came from, every figure of every sensor
and the spreads, the channels clipped in it and, when the window gave no figures, why; with a
specification each figure's deviation in percent and the worst level, and for self-synchronised
exciters their phase (the keys of :data:`vibsep_ros.analysis.exciters.PHASE_KEYS`). The rows
are formatted as a text table, CSV or JSON lines; the trend plot is an SVG drawn from them with the
standard library alone (the offline tools import no matplotlib: the light-numeric-core contract),
one panel per figure, one line per sensor, against the time of the windows' ends.
"""

import dataclasses
import html
import math
from pathlib import Path
from typing import Any

from vibsep_core import spec
from vibsep_core.figures import FIGURE_KEYS
from vibsep_ros.analysis.exciters import PHASE_KEYS
from vibsep_ros.analysis.figures import WindowFigures, worst_deviation

#: Figures drawn in the trend plot, with their axis labels.
PLOTTED = {'stroke_mm': 'stroke, mm', 'acceleration_g': 'acceleration, g', 'working_angle_deg': 'working angle, deg',
           'lateral_mm': 'lateral motion, mm', 'speed_rpm': 'speed, rpm'}
#: Line colours of the sensors (matplotlib's tab10).
COLOURS = ('#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f')
_TEXT_COLUMN = 11


@dataclasses.dataclass(frozen=True)
class TrendRow:
    """One window's figures.

    Attributes
    ----------
    end_ns : int
        Stamp of the window's last sample, ns.
    speed_rpm : float
        nan when the window gave no figures.
    speed_source : str
        ``'shafts/joint_states'`` (the speed channel), ``'fundamental'``, or ``''``.
    figures : dict of str to dict of str to float
        Sensor name (and ``'spread'``) -> figure key -> value.
    samples : int
    rate_hz : float
    clipped : list of str
        Channels with clipped samples in the window.
    error : str or None
        Why the window gave no figures.
    deviation_pct : dict of str to dict of str to float
        Sensor name -> specified figure -> deviation from the nominal, % (empty without a spec).
    spec_level : str
        The worst level against the specification (``OK``, ``WARN``, ``ERROR``; ``''`` without).
    exciters : dict or None
        The exciters' phase (:data:`PHASE_KEYS` and ``locked``), None when not reported.
    """

    end_ns: int
    speed_rpm: float
    speed_source: str
    figures: dict[str, dict[str, float]]
    samples: int
    rate_hz: float
    clipped: list[str]
    error: str | None
    deviation_pct: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    spec_level: str = ''
    exciters: dict[str, float | bool] | None = None


class TrendTable:
    """The rows of a summary, in window order."""

    def __init__(self, spec_keys: tuple[str, ...] = ()) -> None:
        self.rows: list[TrendRow] = []
        self.names: tuple[str, ...] = ()
        self.spec_keys = spec_keys  # the specified figures: deviation columns
        self.with_exciters = False  # phase columns: set by the first row

    def add(self, end_ns: int, names: tuple[str, ...], result: WindowFigures | None, error: str | None,
            clipped: list[str], deviations: dict[str, dict[str, spec.Deviation]] | None = None,
            exciters: dict[str, Any] | None = None) -> TrendRow:
        """Append the row of one window (``result`` None when it gave no figures; ``deviations``
        from the specification and the ``exciters``' phase values when there are any)."""
        if not self.rows:
            self.with_exciters = exciters is not None
        self.names = self.names or tuple(names)
        nan = {key: math.nan for key in FIGURE_KEYS}
        if result is None:
            figures = {name: dict(nan) for name in (*self.names, 'spread')}
            row = TrendRow(end_ns, math.nan, '', figures, 0, math.nan, clipped, error)
        else:
            machine = result.figures
            figures = {name: {key: float(getattr(machine.sensors[name], key)) for key in FIGURE_KEYS}
                       if name in machine.sensors else dict(nan) for name in self.names}
            figures['spread'] = {key: float(machine.spread[key]) for key in FIGURE_KEYS}
            worst = None if deviations is None else worst_deviation(deviations)
            row = TrendRow(result.end_ns, float(machine.speed_rpm), result.speed_source, figures, result.samples,
                           float(result.rate), clipped, error,
                           deviation_pct={name: {key: item.deviation_pct for key, item in items.items()}
                                          for name, items in (deviations or {}).items()},
                           spec_level='' if deviations is None else
                           (spec.Level.OK.name if worst is None else worst.level.name),
                           exciters=None if exciters is None else
                           {key: exciters[key] for key in (*PHASE_KEYS, 'locked')})
        self.rows.append(row)
        return row

    # -- JSON lines ----------------------------------------------------------------------------

    @staticmethod
    def json_row(row: TrendRow) -> dict[str, Any]:
        """The JSON object of a row: ``vibsep monitor --json``'s keys, and ``clipped``, ``error``
        (figures nan as null)."""
        def number(value: float) -> float | None:
            return value if math.isfinite(value) else None

        sensors = {name: {key: number(value) for key, value in values.items()}
                   for name, values in row.figures.items() if name != 'spread'}
        output: dict[str, Any] = {
            'speed_rpm': number(row.speed_rpm), 'sensors': sensors,
            'spread': {key: number(value) for key, value in row.figures['spread'].items()},
            'window': {'end_ns': row.end_ns, 'samples': row.samples, 'rate_hz': number(row.rate_hz),
                       'speed_source': row.speed_source},
            'clipped': row.clipped, 'error': row.error}
        if row.spec_level:
            output['spec'] = {'deviation_pct': {name: {key: number(value) for key, value in values.items()}
                                                for name, values in row.deviation_pct.items()},
                              'level': row.spec_level}
        if row.exciters is not None:
            output['exciters'] = {key: value if isinstance(value, bool) else number(value)
                                  for key, value in row.exciters.items()}
        return output

    # -- CSV -----------------------------------------------------------------------------------

    def csv_columns(self) -> list[str]:
        """``end_s, speed_rpm, speed_source, <sensor>.<figure> ..., spread.<figure> ..., samples,
        rate_hz, clipped, error``; with a specification ``<sensor>.deviation_pct/<figure> ...,
        spec_level``; with the exciters' phase (in the first row) ``exciters.<key> ...``."""
        return (['end_s', 'speed_rpm', 'speed_source']
                + [f'{name}.{key}' for name in (*self.names, 'spread') for key in FIGURE_KEYS]
                + ['samples', 'rate_hz', 'clipped', 'error']
                + [f'{name}.deviation_pct/{key}' for name in self.names for key in self.spec_keys]
                + (['spec_level'] if self.spec_keys else [])
                + ([f'exciters.{key}' for key in (*PHASE_KEYS, 'locked')] if self.with_exciters else []))

    def csv_header(self) -> str:
        """The CSV header line."""
        return ','.join(self.csv_columns())

    def csv_row(self, row: TrendRow) -> str:
        """One CSV line (``nan`` where a figure is undefined; text fields quoted)."""
        values = [f'{row.end_ns * 1e-9:.9g}', repr(row.speed_rpm), row.speed_source]
        values += [repr(row.figures[name][key]) for name in (*self.names, 'spread') for key in FIGURE_KEYS]
        values += [str(row.samples), repr(row.rate_hz), _quote('; '.join(row.clipped)), _quote(row.error or '')]
        values += [repr(row.deviation_pct.get(name, {}).get(key, math.nan)) for name in self.names
                   for key in self.spec_keys]
        values += [row.spec_level] if self.spec_keys else []
        if self.with_exciters:
            phase = row.exciters or {}
            values += [repr(float(phase.get(key, math.nan))) for key in PHASE_KEYS]
            values.append(str(phase['locked']).lower() if 'locked' in phase else '')
        return ','.join(values)

    # -- text ----------------------------------------------------------------------------------

    def _text_keys(self) -> list[tuple[str, str]]:
        return [(name, key) for key in ('stroke_mm', 'working_angle_deg') for name in self.names]

    def _extra_text(self) -> list[str]:
        return (['spec'] if self.spec_keys else []) + (['phase_rad', 'drift'] if self.with_exciters else [])

    def text_header(self) -> str:
        """Column names: end time (s), speed (rpm), each sensor's stroke (mm) and working angle
        (deg), the stroke's spread, the worst level against a specification, the exciters' phase
        difference (rad) and drift (rad/s), notes (the CSV has every figure)."""
        short = {'stroke_mm': 'stroke', 'working_angle_deg': 'angle'}
        names = (['end_s', 'speed_rpm'] + [f'{short[key]}_{name.rsplit("_", 1)[-1]}'
                                           for name, key in self._text_keys()] + ['stroke_spr']
                 + self._extra_text() + ['notes'])
        return ''.join(f'{name:<{_TEXT_COLUMN}}' for name in names).rstrip()

    def text_row(self, row: TrendRow) -> str:
        """One line of the text table."""
        cells = [f'{row.end_ns * 1e-9:.1f}', _fixed(row.speed_rpm, 2)]
        cells += [_fixed(row.figures[name][key], 4) for name, key in self._text_keys()]
        cells.append(_fixed(row.figures['spread']['stroke_mm'], 4))
        if self.spec_keys:
            cells.append(row.spec_level or '-')
        if self.with_exciters:
            phase = row.exciters or {}
            cells += [_fixed(float(phase.get('phase_difference_rad', math.nan)), 3),
                      _fixed(float(phase.get('phase_drift_rad_s', math.nan)), 3)]
        notes = ([row.error] if row.error else []) + row.clipped
        return (''.join(f'{cell:<{_TEXT_COLUMN}}' for cell in cells) + '; '.join(notes)).rstrip()


def _quote(text: str) -> str:
    return '"' + text.replace('"', '""') + '"' if text else ''


def _fixed(value: float, digits: int) -> str:
    return f'{value:.{digits}f}' if math.isfinite(value) else '-'


def _series(table: TrendTable, key: str) -> list[tuple[str, list[float]]]:
    if key == 'speed_rpm':
        return [('speed', [row.speed_rpm for row in table.rows])]
    if key == 'phase_difference_rad':
        return [('phase', [float((row.exciters or {}).get(key, math.nan)) for row in table.rows])]
    return [(name, [row.figures[name][key] for row in table.rows]) for name in table.names]


def write_svg(table: TrendTable, path: str | Path, *, title: str = '') -> Path:
    """Draw the trend of the figures as an SVG file: one panel per :data:`PLOTTED` figure (and
    the exciters' phase difference when the rows have it), one line per sensor against the
    windows' end times (h past 3 h, min past 3 min, else s); gaps where a window gave no figures.

    Returns
    -------
    Path
        The file written.
    """
    width, panel, left, right, top = 900, 150, 80, 120, 40
    times = [row.end_ns * 1e-9 for row in table.rows]
    span = (times[-1] - times[0]) if len(times) > 1 else 1.0
    scale, unit = (3600.0, 'h') if span > 3 * 3600 else (60.0, 'min') if span > 180 else (1.0, 's')
    t0, t1 = (times[0], times[-1]) if len(times) > 1 and span > 0 else (times[0] - 1, times[0] + 1)
    plot_width = width - left - right
    inner = panel - 30  # height of a panel's plot area
    panels = {**PLOTTED, **({'phase_difference_rad': 'phase difference, rad'} if table.with_exciters else {})}
    height = top + panel * len(panels) + 40
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
             f'font-family="sans-serif" font-size="11">',
             f'<rect width="{width}" height="{height}" fill="white"/>',
             f'<text x="{left}" y="20" font-size="13">{html.escape(title)}</text>']
    for index, (key, label) in enumerate(panels.items()):
        y0 = top + index * panel
        series = _series(table, key)
        finite = [value for _, values in series for value in values if math.isfinite(value)]
        low, high = (min(finite), max(finite)) if finite else (0.0, 1.0)
        if high - low < 1e-12 * max(1.0, abs(high)):
            low, high = low - 0.5 * max(abs(low) * 1e-3, 1e-9), high + 0.5 * max(abs(high) * 1e-3, 1e-9)
        margin = 0.05 * (high - low)
        low, high = low - margin, high + margin

        def x(time: float) -> float:
            return left + plot_width * (time - t0) / (t1 - t0)

        def y(value: float, y0: float = y0, low: float = low, high: float = high) -> float:
            return y0 + inner * (high - value) / (high - low)

        parts.append(f'<rect x="{left}" y="{y0}" width="{plot_width}" height="{inner}" fill="none" stroke="#888"/>')
        parts.append(f'<text x="{left - 6}" y="{y0 + 10}" text-anchor="end">{high:.4g}</text>')
        parts.append(f'<text x="{left - 6}" y="{y0 + inner}" text-anchor="end">{low:.4g}</text>')
        parts.append(f'<text x="{left - 6}" y="{y0 + inner / 2 + 4}" text-anchor="end">{html.escape(label)}</text>')
        for number, (name, values) in enumerate(series):
            colour = COLOURS[number % len(COLOURS)]
            runs: list[list[str]] = [[]]
            for time, value in zip(times, values, strict=True):
                if math.isfinite(value):
                    runs[-1].append(f'{x(time):.1f},{y(value):.1f}')
                elif runs[-1]:
                    runs.append([])
            for run in runs:
                if len(run) > 1:
                    parts.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.2" '
                                 f'points="{" ".join(run)}"/>')
                elif run:
                    cx, cy = run[0].split(',')
                    parts.append(f'<circle cx="{cx}" cy="{cy}" r="1.5" fill="{colour}"/>')
            if len(series) > 1 or number == 0:
                parts.append(f'<text x="{left + plot_width + 8}" y="{y0 + 12 + 13 * number}" '
                             f'fill="{colour}">{html.escape(name)}</text>')
    bottom = top + panel * len(panels) - 30
    parts.append(f'<text x="{left}" y="{bottom + 16}">{(t0 - times[0]) / scale:.4g} {unit}</text>')
    parts.append(f'<text x="{left + plot_width}" y="{bottom + 16}" text-anchor="end">'
                 f'{(t1 - times[0]) / scale:.4g} {unit} (window end, from t = {times[0]:.1f} s)</text>')
    parts.append('</svg>')
    path = Path(path)
    path.write_text('\n'.join(parts) + '\n', encoding='utf-8')
    return path
