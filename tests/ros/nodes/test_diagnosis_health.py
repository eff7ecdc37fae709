"""What the live diagnosis publishes of a diagnosis: ``monitor/health`` and the ``/diagnostics`` level.

The diagnoses come from the core's nonlinear model read by its virtual sensors (default noise),
as the node's worker makes them (:func:`vibsep_ros.analysis.health.window_diagnosis` calls the
same :func:`vibsep_core.diagnosis.diagnose`); the node publishes exactly these arrays and levels.
"""

import functools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import diagnosis, integrate, sensors
from vibsep_core.params import load_params
from vibsep_ros.analysis.health import ERROR, OK, WARN, health_level
from vibsep_ros.nodes.diagnosis import _estimate_values, health_array

DECK = (-0.1, 0.0, 0.0)  # material 0.1 m above the frame's centre of mass (paper x points down)
NOMINAL = load_params().replace(beta=math.pi / 4)


@functools.lru_cache(maxsize=4)
def _diagnosis(case, assumed_position=DECK):
    machine = {'healthy': NOMINAL, 'weak_spring': NOMINAL.replace(spring_stiffness_factors=[1, 1, 0.6, 1]),
               'material': NOMINAL.replace(material_mass=5.2, material_position=DECK)}[case]
    run = integrate.simulate(machine, 28.0)
    samples = sensors.read_trajectory(sensors.SensorSet.corners(NOMINAL), run)
    return diagnosis.diagnose(samples.linear_acceleration, samples.rate,
                              NOMINAL.replace(material_position=assumed_position),
                              shaft_angle=np.interp(samples.t, run.t, run.q[:, 6]))


def _values(array, name):
    status = next(s for s in array.status if s.name == name)
    return {kv.key: kv.value for kv in status.values}


@pytest.mark.parametrize('case, assumed, level, words', [
    ('healthy', DECK, OK, 'no fault found'),
    ('weak_spring', DECK, ERROR, 'spring 3 at 0.6'),
    ('material', DECK, WARN, 'overload: about 5.2 kg on the deck'),
    ('material', (0.0, 0.0, 0.0), WARN, 'the model does not explain these data: relative residual'),
], ids=['healthy', 'weak-spring', 'overload', 'unexplained'])
def test_the_level_and_the_health_array_say_what_the_diagnosis_found(case, assumed, level, words):
    result = _diagnosis(case, assumed)
    got, reason = health_level(result)
    assert got == level and reason.startswith(words), reason
    findings = _values(health_array(result, 123), 'findings')
    assert findings['explained'] == str(result.explained).lower()
    assert_allclose(float(findings['chi_square']), result.chi_square, rtol=1e-12)
    assert_allclose(float(findings['material_mass_kg']), result.material_mass_kg, rtol=1e-12)
    assert float(findings['residual']) == result.residual
    assert _estimate_values(result)['explained'] == findings['explained']
    if words.startswith('the model does not explain'):
        # No spring is shown as weak: none is observable, so the view greys them.
        assert all(_values(health_array(result, 123), f'spring_{i}')['observable'] == 'false' for i in range(1, 5))
