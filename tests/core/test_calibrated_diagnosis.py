"""From coast-down to diagnosis: a machine the code has never seen, calibrated, then diagnosed.

The machine differs from the paper's drawing (frame mass +20 %, leaf springs -20 % / +20 %,
damping -25 %) and runs at beta = 45 deg with the default sensor noise. Its coast-down (the
motor switched off, the shafts against their bearings' friction) is recorded by the nonlinear
twin (``passage_recordings.record_passage``) and ``calibrate`` fits it from the paper's nominal.
Two steady runs of the same machine follow: 10 % of its frame mass on the deck, and exciter 2 at
0.8. Against the calibrated machine ``diagnose`` must recover the mass within 20 % and the
factor within 0.05 and name each cause; against the paper's nominal it must not give a confident
answer (it says the model does not explain the data, or at least does not name the wrong cause
with confidence).
"""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from passage_recordings import changed_machine, record_passage

from vibsep_core import calibrate, diagnosis, identify, integrate, sensors

#: Material 0.1 m above the frame's centre of mass (paper x points down), on the deck.
DECK = (-0.1, 0.0, 0.0)
#: The machine that differs from its drawing: factors on the paper's values.
CHANGES = {"mass": 1.2, "k_y": 0.8, "k_z": 1.2, "k_x": 1.2, "damping": 0.75}
#: Bearing friction, N m per shaft: to rest from 1000 rpm in about 25 s.
COAST_FRICTION = 0.06
STEADY_S = 28.0  # 8 s to settle, the 20 s the diagnosis needs
RUNS = {"overload": {"material": 0.1}, "weak_exciter": {"unbalance_factors": [1.0, 0.8]}}


@pytest.fixture(scope="module")
def drawing(paper_params):
    """The paper's machine as drawn, at beta = 45 deg, material (if any) expected on the deck."""
    return paper_params.replace(beta=math.pi / 4, material_position=DECK,
                                bearing_friction_torque=COAST_FRICTION)


@pytest.fixture(scope="module")
def machine(drawing):
    return changed_machine(drawing, **CHANGES)


@pytest.fixture(scope="module")
def calibration(drawing, machine):
    coast = record_passage(machine, duration=32.0, steady_s=4.0, coast=True, rate=500.0, seed=31)
    passage = identify.passage_from_sensors(coast.stamps_ns, coast.acceleration, coast.names,
                                            coast.stamps_ns, coast.shaft_angle)
    return calibrate.calibrate([passage], drawing)


@pytest.fixture(scope="module")
def steady_runs(machine):
    """Each run's accelerations (n, 4, 3), rate and shaft angle (n,)."""
    runs = {}
    for index, (name, change) in enumerate(RUNS.items()):
        changed = (machine.replace(material_mass=change["material"] * machine.M) if "material" in change
                   else machine.replace(unbalance_factors=change["unbalance_factors"]))
        run = integrate.simulate(changed, STEADY_S)
        samples = sensors.read_trajectory(sensors.SensorSet.corners(changed, seed=40 + index), run)
        runs[name] = (samples.linear_acceleration, samples.rate, np.interp(samples.t, run.t, run.q[:, 6]))
    return runs


def test_the_calibrated_machine_is_the_changed_one(machine, calibration):
    determined = [key for key in calibrate.DEFAULT_FREE if key not in calibration.not_determined]
    print({key: (calibration.parameters[key], getattr(machine, key)) for key in calibrate.DEFAULT_FREE},
          calibration.not_determined)
    assert {"M", "k_y", "k_z", "b_y", "b_z", "y_d"} <= set(determined)
    assert_allclose([calibration.parameters[key] for key in determined], [getattr(machine, key) for key in determined],
                    rtol=0.05)


@pytest.mark.parametrize("case", RUNS)
def test_against_the_calibrated_machine_the_cause_is_named(machine, calibration, steady_runs, case):
    acceleration, rate, angle = steady_runs[case]
    found = diagnosis.diagnose(acceleration, rate, calibration.params, shaft_angle=angle)
    print(case, found.findings, found.material_mass_kg, found.unbalance_factors, found.residual)
    assert found.explained
    if case == "overload":
        mass = RUNS[case]["material"] * machine.M
        assert found.material_found
        assert_allclose(found.material_mass_kg, mass, rtol=0.2)
        assert_allclose(found.unbalance_factors, [1, 1], atol=0.05)
        assert len(found.findings) == 1 and found.findings[0].startswith(
            f"{diagnosis.OVERLOAD}: about {found.material_mass_kg:.2g} kg on the deck"), found.findings
    else:
        assert not found.material_found and abs(found.material_mass_kg) < 0.02 * machine.M
        assert_allclose(found.unbalance_factors, [1, 0.8], atol=0.05)
        assert len(found.findings) == 1 and found.findings[0].startswith("exciter 2 at 8"), found.findings
    assert_allclose(found.spring_stiffness_factors, [1, 1, 1, 1], atol=0.05)


@pytest.mark.parametrize("case", RUNS)
def test_against_the_paper_nominal_no_confident_wrong_answer(drawing, steady_runs, case):
    acceleration, rate, angle = steady_runs[case]
    found = diagnosis.diagnose(acceleration, rate, drawing, shaft_angle=angle)
    print(case, found.findings, found.residual, found.chi_square)
    assert not found.explained, found.findings
    assert found.findings[0].startswith(diagnosis.UNEXPLAINED)
    assert not found.observable.any()
