"""Sifting-surface trajectory metrics against analytic trajectories, and on the paper case."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vibsep_core import analysis, integrate, params, sifting

# Whole periods sampled uniformly: the PCA semi-axes are then exact (discrete orthogonality).
PHASES = 2.0 * np.pi * np.arange(5 * 64) / 64


def _harmonic(major_vector, minor_vector, offset=(0.01, -0.2, 0.3)):
    """Ellipse u = a cos + b sin (a, b orthogonal) around an offset rest position."""
    return (np.asarray(offset) + np.outer(np.cos(PHASES), major_vector)
            + np.outer(np.sin(PHASES), minor_vector))


def _unit(inclination_deg, azimuth_deg=0.0):
    """Unit vector inclined by the angle from the sifting surface (up = -x), azimuth from +y."""
    inc, az = np.radians(inclination_deg), np.radians(azimuth_deg)
    return np.array([-np.sin(inc), np.cos(inc) * np.cos(az), np.cos(inc) * np.sin(az)])


@pytest.mark.parametrize("inclination_deg", [0.0, 15.0, 45.0, 73.0, 90.0])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_line_has_rectilinearity_zero_and_its_inclination(inclination_deg, sign):
    amplitude = 2.5e-3
    metrics = sifting.trajectory_metrics(
        _harmonic(sign * amplitude * _unit(inclination_deg), np.zeros(3)))
    assert_allclose(metrics.amplitude_m, amplitude, rtol=1e-12)
    assert_allclose(metrics.peak_to_peak_m, 2 * amplitude, rtol=1e-12)
    assert metrics.rectilinearity < 1e-6
    assert_allclose(metrics.direction_deg, inclination_deg, atol=1e-6)
    assert_allclose(np.abs(metrics.direction @ _unit(inclination_deg)), 1.0, atol=1e-12)


@pytest.mark.parametrize("normal", [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.3, -0.5, 0.8)])
def test_circle_has_rectilinearity_one(normal):
    normal = np.asarray(normal) / np.linalg.norm(normal)
    first = np.cross(normal, [0.1, 0.7, -0.2])
    first /= np.linalg.norm(first)
    second = np.cross(normal, first)
    radius = 1e-3
    metrics = sifting.trajectory_metrics(_harmonic(radius * first, radius * second))
    assert_allclose(metrics.rectilinearity, 1.0, rtol=1e-9)
    assert_allclose(metrics.amplitude_m, radius, rtol=1e-12)


@pytest.mark.parametrize("ratio", [0.05, 0.3, 0.8])
def test_ellipse_axes_and_ratio(ratio):
    major = 4e-3 * _unit(30.0, 20.0)
    minor_direction = np.cross(major, [0.0, 0.0, 1.0])
    minor = ratio * 4e-3 * minor_direction / np.linalg.norm(minor_direction)
    metrics = sifting.trajectory_metrics(_harmonic(major, minor))
    assert_allclose(metrics.amplitude_m, 4e-3, rtol=1e-12)
    assert_allclose(metrics.minor_amplitude_m, ratio * 4e-3, rtol=1e-9)
    assert_allclose(metrics.rectilinearity, ratio, rtol=1e-9)
    assert_allclose(metrics.direction_deg, 30.0, atol=1e-8)


def test_standing_point_has_no_direction():
    metrics = sifting.trajectory_metrics(_harmonic(np.full(3, 1e-16), np.zeros(3)))
    assert metrics.amplitude_m < sifting.MIN_RESOLVED_AMPLITUDE_M
    assert np.isnan(metrics.direction_deg) and np.isnan(metrics.rectilinearity)


@pytest.mark.parametrize("samples, message", [
    (np.zeros((10, 2)), "shape"),
    (np.zeros((2, 3)), "shape"),
    (np.full((10, 3), np.nan), "finite"),
])
def test_bad_trajectory_is_rejected(samples, message):
    with pytest.raises(ValueError, match=f"displacement: .*{message}"):
        sifting.trajectory_metrics(samples)


@pytest.mark.parametrize("directions, expected_spread_deg", [
    ([_unit(10.0), _unit(30.0), _unit(25.0)], 20.0),          # inclination differs
    ([_unit(0.0, 0.0), _unit(0.0, 40.0)], 40.0),               # azimuth differs
    ([_unit(89.0, 0.0), _unit(89.0, 180.0)], 2.0),             # across the vertical: no wrap
    ([_unit(12.0, 5.0)] * 3, 0.0),
])
def test_direction_spread_is_largest_angle_between_axes(directions, expected_spread_deg):
    metrics = [sifting.trajectory_metrics(_harmonic(1e-3 * d, np.zeros(3))) for d in directions]
    assert_allclose(sifting.uniformity(metrics)["direction_spread_deg"], expected_spread_deg,
                    atol=1e-6)


def test_amplitude_spread_is_range_over_mean():
    metrics = [sifting.trajectory_metrics(_harmonic(a * _unit(5.0), np.zeros(3)))
               for a in (1e-3, 2e-3, 3e-3)]
    assert_allclose(sifting.uniformity(metrics)["amplitude_spread"], 1.0, rtol=1e-12)


def test_paper_case_surface_moves_along_the_force(paper_runs):
    """beta = 0: the force is along y, in the surface; every point moves about equally with it."""
    result = sifting.analyse(paper_runs["exact"])
    assert len(result.points) == 9
    y_amplitude = analysis.steady_state(paper_runs["exact"])["y"]["amplitude"]
    for metrics in result.points:
        assert_allclose(metrics.amplitude_m, y_amplitude, rtol=0.1)
        assert metrics.direction_deg < 0.5
        assert abs(metrics.direction[1]) > 0.99
    centre = result.points[4]  # (x_1, 0, 0): on the axes of the rotations, moves as the centre
    assert_allclose(centre.amplitude_m, y_amplitude, rtol=1e-3)
    fields = sifting.json_fields(result)
    assert [p["local_position_m"] for p in fields["sifting_points"]] == result.local_points.tolist()
    assert set(fields["sifting_uniformity"]) == {"amplitude_spread", "direction_spread_deg"}


@pytest.mark.parametrize("beta_deg", [20.0, 45.0])
def test_inclined_force_gives_its_inclination(beta_deg):
    """The trajectory of the surface centre is inclined by beta to the surface."""
    run = integrate.simulate(params.load_params().replace(beta=np.radians(beta_deg)), 4.0)
    centre = sifting.analyse(run, local_points=np.array([[0.0, 0.0, 0.0]])).points[0]
    assert_allclose(centre.direction_deg, beta_deg, atol=0.5)
    assert centre.rectilinearity < 0.01


def test_bad_points_are_rejected(paper_runs):
    with pytest.raises(ValueError, match="local_points"):
        sifting.analyse(paper_runs["exact"], local_points=np.zeros((3, 2)))


def test_surface_plane_offset_adds_the_rocking_lever_arm(paper_runs):
    """A point (x_s, 0, 0) moves as y + x_s phi (small angles): phasors from the steady state."""
    run = paper_runs["exact"]
    steady = analysis.steady_state(run)
    phasor = {n: steady[n]["amplitude"] * np.exp(1j * steady[n]["phase_rad"]) for n in ("y", "phi")}
    x_s = -0.5
    expected = abs(phasor["y"] + x_s * phasor["phi"])
    assert abs(expected / steady["y"]["amplitude"] - 1) > 2e-3  # the lever arm is visible
    result = sifting.analyse(run, x_s=x_s)
    assert_allclose(result.local_points[:, 0], x_s)
    # PCA also sees the residual 3.2 Hz transient (a few 1e-4, see test_spectrum).
    assert_allclose(result.points[4].amplitude_m, expected, rtol=5e-4)
