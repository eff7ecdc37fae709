"""The figures against the machine's specification in the Rerun scene, read back from the .rrd:
the nominal and the bands beside the sensors' values, and a text line per figure coloured by
its worst sensor's level; from the scene's own spec or from the monitor's metrics keys."""

from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from numpy.testing import assert_allclose
from rerun.chunk import RrdReader
from rrd_reading import close_and_verify, temporal_rows, view_names

import vibsep_core
from vibsep_core.figures import MachineFigures, PointFigures
from vibsep_core.params import ParameterError, load_params
from vibsep_core.spec import load_spec, parse_spec
from vibsep_ros.analysis.figures import WindowFigures, spec_deviations
from vibsep_ros.interface import DEFAULT_SENSOR_NAMES
from vibsep_ros.nodes.monitor import metrics_array
from vibsep_ros.viz.convert import main as rerun_main
from vibsep_ros.viz.scene import FIGURES, SPEC_TEXT, SeparatorScene, spec_entity

SPEC = {'stroke_mm': {'nominal': 5.0, 'warn_pct': 10, 'error_pct': 25},
        'working_angle_deg': {'nominal': 45.0, 'warn_abs': 3}}
STAMPS = [1_000_000_000, 2_000_000_000]
DEFAULT_PARAMS = Path(vibsep_core.__file__).with_name('data') / 'default_params.yaml'


def _machine(k):
    """Sensor i's stroke ``5 + 0.1 i + k`` mm, working angle ``45 - 2 i`` deg."""
    sensors = {name: PointFigures(
        speed_rpm=1000.0, stroke_mm=5.0 + 0.1 * i + k, acceleration_g=4.0,
        working_angle_deg=45.0 - 2 * i, lateral_mm=0.01, rectilinearity=0.01,
        displacement_harmonics=np.zeros((1, 3), complex), revolutions=30)
        for i, name in enumerate(DEFAULT_SENSOR_NAMES)}
    return MachineFigures(speed_rpm=1000.0, sensors=sensors,
                          spread=dict.fromkeys(FIGURES[:-1], 0.1),
                          range=dict.fromkeys(FIGURES[:-1], 1.0))


def _metrics(k, spec=None):
    machine = _machine(k)
    window = WindowFigures(figures=machine, end_ns=STAMPS[k], samples=1000, rate=500.0,
                           speed_source='shafts/joint_states')
    return metrics_array(window, 'test', deviations=None if spec is None
                         else spec_deviations(spec, machine))


def _record(path, messages, spec=None):
    recording = rr.RecordingStream('vibsep', recording_id=path.stem)
    recording.save(path)
    scene = SeparatorScene(recording, load_params(), spectrum_coordinate='y', spec=spec)
    for message in messages:
        scene.on_metrics(message)
    scene.flush()
    close_and_verify(recording, path)
    return scene


def _rows(path, entity, *columns):
    """:func:`temporal_rows` with each column's one value of a row."""
    return {t: tuple(v[0] for v in values) for t, values in temporal_rows(path, entity, *columns).items()}


def _style(path, entity):
    """(name, (r, g, b)) of a series' static SeriesLines."""
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == '/' + entity and chunk.is_static:
            batch = chunk.to_record_batch()
            color = batch.column('SeriesLines:colors').to_pylist()[0][0]
            return (batch.column('SeriesLines:names').to_pylist()[0][0],
                    [(color >> 24) & 0xFF, (color >> 16) & 0xFF, (color >> 8) & 0xFF])
    return None


GREEN, AMBER, RED = [40, 170, 60], [240, 170, 0], [210, 30, 30]


def test_the_spec_of_the_scene_draws_nominal_and_bands_and_levels_each_figure(tmp_path):
    """Strokes 5.0-5.3 mm (window 1) are within 10 % of 5 mm; 6.0-6.3 mm (window 2) are
    +20 to +26 %: WARN, and ERROR for 6.3 (past 25 %). The working angles 45, 43, 41, 39 deg
    against 45 +- 3 deg: corner_3 and corner_4 are WARN."""
    path = tmp_path / 'spec.rrd'
    _record(path, [_metrics(0), _metrics(1)], spec=parse_spec(SPEC))
    expected = {'nominal': (5.0, 'nominal 5 mm', GREEN),
                'warn_low': (4.5, 'WARN ±10 %', AMBER), 'warn_high': (5.5, 'WARN ±10 %', AMBER),
                'error_low': (3.75, 'ERROR ±25 %', RED), 'error_high': (6.25, 'ERROR ±25 %', RED)}
    for bound, (value, name, color) in expected.items():
        entity = spec_entity('stroke_mm', bound)
        series = _rows(path, entity, 'Scalars:scalars')
        assert list(series) == STAMPS, entity
        assert_allclose([v[0] for v in series.values()], value, rtol=1e-12)
        assert _style(path, entity) == (name, color)
    # The working angle has a WARN band only.
    assert _rows(path, spec_entity('working_angle_deg', 'error_high'), 'Scalars:scalars') == {}
    stroke = _rows(path, f'{SPEC_TEXT}/stroke_mm', 'TextLog:text', 'TextLog:level')
    assert [level for _, level in stroke.values()] == ['INFO', 'ERROR']
    assert stroke[STAMPS[0]][0] == (
        'stroke (mm) against nominal 5 mm (WARN ±10 %, ERROR ±25 %): corner_1 5 (+0.0 %) OK, '
        'corner_2 5.1 (+2.0 %) OK, corner_3 5.2 (+4.0 %) OK, corner_4 5.3 (+6.0 %) OK')
    assert stroke[STAMPS[1]][0].endswith(
        'corner_1 6 (+20.0 %) WARN, corner_2 6.1 (+22.0 %) WARN, corner_3 6.2 (+24.0 %) WARN, '
        'corner_4 6.3 (+26.0 %) ERROR')
    angle = _rows(path, f'{SPEC_TEXT}/working_angle_deg', 'TextLog:level', 'TextLog:color')
    assert [level for level, _ in angle.values()] == ['WARN', 'WARN']
    assert {(c >> 24, (c >> 16) & 0xFF, (c >> 8) & 0xFF) for _, c in angle.values()} == {
        tuple(AMBER)}
    (names,) = view_names(path)
    assert 'figures against the specification' in names


def test_without_a_spec_of_its_own_the_scene_shows_the_monitors(tmp_path):
    """The monitor's ``nominal/<figure>`` and ``level/<figure>`` keys: the nominal (no bands:
    the keys do not carry them) and the levels the monitor found, the same as above."""
    path = tmp_path / 'monitor.rrd'
    spec = parse_spec(SPEC)
    scene = _record(path, [_metrics(0, spec), _metrics(1, spec)])
    assert scene.spec is None and scene.spec_shown
    nominal = _rows(path, spec_entity('stroke_mm', 'nominal'), 'Scalars:scalars')
    assert {t: v[0] for t, v in nominal.items()} == dict.fromkeys(STAMPS, 5.0)
    assert _rows(path, spec_entity('stroke_mm', 'warn_high'), 'Scalars:scalars') == {}
    stroke = _rows(path, f'{SPEC_TEXT}/stroke_mm', 'TextLog:text', 'TextLog:level')
    assert [level for _, level in stroke.values()] == ['INFO', 'ERROR']
    assert stroke[STAMPS[1]][0] == (
        'stroke (mm) against nominal 5 mm: corner_1 6 (+20.0 %) WARN, corner_2 6.1 (+22.0 %) '
        'WARN, corner_3 6.2 (+24.0 %) WARN, corner_4 6.3 (+26.0 %) ERROR')
    # The layout without the text log at the start, then with it.
    first, then = sorted(view_names(path), key=len)
    assert then - first == {'figures against the specification'}


def test_no_spec_no_spec_views(tmp_path):
    path = tmp_path / 'none.rrd'
    scene = _record(path, [_metrics(0), _metrics(1)])
    assert not scene.spec_shown
    entities = {chunk.entity_path for chunk in RrdReader(path).stream()}
    assert not any('/spec' in entity for entity in entities)
    (names,) = view_names(path)
    assert 'figures against the specification' not in names


def _parameter_file(path, spec_yaml):
    """The shipped parameters with a ``spec:`` section."""
    path.write_text(DEFAULT_PARAMS.read_text() + '\nspec:\n' + spec_yaml)
    return path


def test_spec_read_from_the_parameter_file(tmp_path):
    """The visualizer's ``params_file`` (and ``vibsep rerun --config``) is read by load_spec."""
    config = _parameter_file(tmp_path / 'machine.yaml',
                             '  stroke_mm: {nominal: 5.0, warn_pct: 10, error_pct: 25}\n')
    path = tmp_path / 'file.rrd'
    _record(path, [_metrics(1)], spec=load_spec(config))
    assert _rows(path, f'{SPEC_TEXT}/stroke_mm', 'TextLog:level') == {STAMPS[1]: ('ERROR',)}


def test_vibsep_rerun_refuses_a_bad_spec_in_one_line(tmp_path, capsys):
    config = _parameter_file(tmp_path / 'bad.yaml', '  stroke_mm: {nominal: 5.0, warn_pct: 0}\n')
    assert rerun_main([str(tmp_path / 'missing-bag'), '--config', str(config),
                       '-o', str(tmp_path / 'x.rrd')]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith('vibsep rerun: spec.stroke_mm.warn_pct: must be a number in (0, 1000]')
    with pytest.raises(ParameterError):
        load_spec(config)
