"""The scene's choices that are plain functions: which coordinate the spectrum shows, and the
colour of a spring's stiffness factor."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from vibsep_core.params import load_params
from vibsep_core.sensors import corner_positions
from vibsep_ros.viz.scene import (
    FRAME_COORDINATES,
    spectrum_choice,
    spring_lever_arms,
    spring_points,
    stiffness_color,
)

TIMES = np.linspace(0.0, 2.0, 401)
OMEGA = 104.72  # rad/s


def _motion(amplitudes):
    """Samples (n, 6) of ``(x, y, z, psi, theta, phi)`` moving with the given amplitudes."""
    phases = np.arange(6)  # distinct, so no coordinate is a copy of another
    return np.asarray(amplitudes) * np.cos(OMEGA * TIMES[:, None] + phases)


def test_springs_are_drawn_at_the_sensors_corner_points():
    p = load_params().replace(x_1=0.05)  # the shipped x_1 is 0: a sign slip would not show
    assert_array_equal(spring_points(p), corner_positions(p))


def test_lever_arms_are_the_spring_point_distances_from_the_axes():
    p = load_params()
    # Spring point (x_1, y_1, z_1): about x it swings on hypot(y_1, z_1), and so on.
    assert spring_lever_arms(p) == pytest.approx(
        [np.hypot(p.y_1, p.z_1), np.hypot(p.x_1, p.z_1), np.hypot(p.x_1, p.y_1)], rel=1e-12)


@pytest.mark.parametrize('amplitudes, lever_arms, expected', [
    # y moves most (beta = 0 moves x only by 1e-8 m).
    ([1e-8, 2e-3, 1e-4, 1e-5, 1e-5, 1e-4], [0.37, 0.29, 0.235], 'y'),
    # psi is 4e-3 rad at a 0.5 m lever arm: 2e-3 m, more than y's 1.5e-3 m.
    ([1e-8, 1.5e-3, 1e-4, 4e-3, 1e-5, 1e-5], [0.5, 0.29, 0.235], 'psi'),
    # The same psi at a 0.3 m lever arm is 1.2e-3 m: y, though psi is larger in its own unit.
    ([1e-8, 1.5e-3, 1e-4, 4e-3, 1e-5, 1e-5], [0.3, 0.29, 0.235], 'y'),
])
def test_the_coordinate_moving_most_at_the_spring_points_is_chosen(amplitudes, lever_arms,
                                                                   expected):
    chosen = spectrum_choice(_motion(amplitudes), lever_arms)
    assert FRAME_COORDINATES[chosen] == expected


@pytest.mark.parametrize('y_amplitude, expected', [
    (1.05e-3, 'x'),  # 5 % more than x: within the margin, x stays
    (1.2e-3, 'y'),   # 20 % more: y
])
def test_the_shown_coordinate_stays_unless_another_moves_clearly_more(y_amplitude, expected):
    motion = _motion([1e-3, y_amplitude, 0, 0, 0, 0])
    chosen = spectrum_choice(motion, [0.37, 0.29, 0.235], current=0, margin=0.1)
    assert FRAME_COORDINATES[chosen] == expected


GREEN, AMBER, RED, GREY = [40, 170, 60], [240, 170, 0], [210, 30, 30], [150, 150, 150]


@pytest.mark.parametrize('factor, expected', [
    (1.3, GREEN), (1.0, GREEN),
    (0.85, AMBER),
    (0.7, RED), (0.4, RED),
    # Two thirds of the way from green (1.0) to amber (0.85), by hand.
    (0.9, [round(40 + 2 / 3 * 200), 170, round(60 - 2 / 3 * 60)]),
    # Halfway from amber to red.
    (0.775, [225, 100, 15]),
    (float('nan'), GREY),
])
def test_stiffness_colour_map(factor, expected):
    assert_array_equal(stiffness_color(factor), expected)


def test_the_colour_map_follows_the_limits_given():
    assert_array_equal(stiffness_color(0.9, warn=0.9, error=0.5), AMBER)
    assert_array_equal(stiffness_color(0.5, warn=0.9, error=0.5), RED)
