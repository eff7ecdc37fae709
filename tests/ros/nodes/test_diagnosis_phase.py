"""The diagnosis's estimates keep a phase of their own: a fleet's twins do not estimate at once."""

import pytest
from rclpy.parameter import Parameter

from vibsep_ros.nodes import diagnosis

PERIOD_S = 40.0  # long: no estimate falls due while the test looks at the timer


@pytest.mark.parametrize('fraction', [0.05, 0.3, 1.0])
def test_the_first_estimate_comes_after_a_random_fraction_of_the_period_then_every_period(
        ros, monkeypatch, fraction):
    context, _, add = ros
    drawn = []

    def uniform(low, high):
        drawn.append((low, high))
        return fraction

    monkeypatch.setattr(diagnosis.random, 'uniform', uniform)
    node = add(diagnosis.DiagnosisNode(
        context=context, namespace=f'/phase_{round(100 * fraction)}',
        parameter_overrides=[Parameter('period_s', value=PERIOD_S)]))
    assert drawn == [(0.05, 1.0)]
    first_ns = node._timer.time_until_next_call()
    # Up to 1 s of the test's own running between the timer's start and this look.
    assert fraction * PERIOD_S - 1.0 < first_ns * 1e-9 <= fraction * PERIOD_S
    node._on_tick()  # the phase has passed (no samples: a WARN status, no estimate)
    assert node._timer.timer_period_ns == round(PERIOD_S * 1e9)
    assert PERIOD_S - 1.0 < node._timer.time_until_next_call() * 1e-9 <= PERIOD_S
    node._on_tick()  # later ticks leave the period as it is
    assert node._timer.timer_period_ns == round(PERIOD_S * 1e9)
