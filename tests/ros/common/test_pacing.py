"""The simulator's wall-clock schedule against a fake clock, without ROS."""

import pytest

from vibsep_ros.common.pacing import Pacer, Tick

DT = 2.0 ** -10  # s; binary-exact, so that wall times in steps add up exactly


class FakeClock:
    """Monotonic seconds that move only when told to."""

    def __init__(self, now: float = 100.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def pacer(clock, **pace):
    return Pacer(DT, clock=clock, **{'real_time_factor': 1.0, 'steps_per_tick': 20,
                                      'max_catch_up': 1000, **pace})


def test_the_first_tick_anchors_and_owes_nothing():
    clock = FakeClock()
    pace = pacer(clock)
    assert pace.anchor_wall is None
    assert pace.tick(7) == Tick(7, False)
    assert (pace.anchor_wall, pace.anchor_step) == (100.0, 7)


@pytest.mark.parametrize('rtf', [0.5, 1.0, 2.0])
def test_on_time_ticks_integrate_rtf_times_the_wall_time_since_the_anchor(rtf):
    clock = FakeClock()
    pace = pacer(clock, real_time_factor=rtf)
    step = 0
    pace.tick(step)
    for _ in range(50):
        clock.now += 20 * DT / rtf  # one timer period: 20 steps of simulation time
        step = pace.tick(step).target_step
    assert step == 50 * 20
    assert (pace.late_ticks, pace.overruns, pace.anchor_step) == (0, 0, 0)


def test_a_late_tick_is_caught_up_within_the_bound_and_counted_late():
    clock = FakeClock()
    pace = pacer(clock)
    pace.tick(0)
    clock.now += 50 * DT  # 50 steps due against 20 a tick
    assert pace.tick(0) == Tick(50, False)
    assert (pace.late_ticks, pace.overruns) == (1, 0)


@pytest.mark.parametrize('rtf', [0.5, 1.0, 2.0])
def test_the_worst_lag_of_a_span_is_its_latest_tick_and_the_next_span_starts_at_0(rtf):
    clock = FakeClock()
    pace = pacer(clock, real_time_factor=rtf)
    step = pace.tick(0).target_step
    # Ticks 30, 70 and 45 steps of simulation time late, each caught up.
    for late_steps in (30, 70, 45):
        clock.now += (20 + late_steps) * DT / rtf
        step = pace.tick(step).target_step
    assert pace.take_worst_lag() == pytest.approx(70 * DT / rtf, rel=1e-12)
    clock.now += 20 * DT / rtf
    pace.tick(step)
    assert pace.take_worst_lag() == 0.0


def test_beyond_the_bound_only_the_bound_is_integrated_and_the_caller_anchors_again():
    clock = FakeClock()
    pace = pacer(clock, max_catch_up=1000)
    pace.tick(0)
    clock.now += 1300 * DT  # 1300 steps due
    tick = pace.tick(0)
    assert tick == Tick(1000, True)
    assert (pace.late_ticks, pace.overruns) == (1, 1)
    pace.anchor(tick.target_step)  # as the simulator does, at the step it reached
    assert (pace.anchor_wall, pace.anchor_step) == (100.0 + 1300 * DT, 1000)
    clock.now += 20 * DT
    assert pace.tick(1000) == Tick(1020, False)  # paced from the new anchor: no racing
    assert pace.overruns == 1


def test_as_fast_as_possible_runs_a_tick_of_steps_per_tick():
    clock = FakeClock()
    pace = pacer(clock, real_time_factor=0.0, steps_per_tick=20)
    assert pace.tick_period == 0.0
    assert pace.tick(40) == Tick(60, False)
    clock.now += 10.0  # wall time does not matter
    assert pace.tick(60) == Tick(80, False)


def test_as_fast_as_possible_beyond_the_bound_is_an_overrun():
    pace = pacer(FakeClock(), real_time_factor=0.0, steps_per_tick=20, max_catch_up=5)
    assert pace.tick(0) == Tick(5, True)
    assert (pace.late_ticks, pace.overruns) == (0, 1)


def test_unanchor_anchors_again_at_the_next_tick():
    clock = FakeClock()
    pace = pacer(clock)
    pace.tick(0)
    pace.unanchor()
    clock.now += 5.0  # a pause before spinning: no lag to catch up
    assert pace.tick(0) == Tick(0, False)
    assert (pace.anchor_wall, pace.late_ticks, pace.overruns) == (105.0, 0, 0)


def test_a_new_pace_keeps_the_anchor_and_sets_the_tick_period():
    clock = FakeClock()
    pace = pacer(clock, real_time_factor=2.0, steps_per_tick=20)
    assert pace.tick_period == 10 * DT
    pace.tick(0)
    pace.set_pace(0.5, 40, 100)
    assert pace.tick_period == 80 * DT
    assert (pace.anchor_wall, pace.anchor_step) == (100.0, 0)


@pytest.mark.parametrize('arguments, message', [
    ({'dt': 0.0}, r'dt: must be > 0 s \(got 0.0\)'),
    ({'real_time_factor': -1.0}, r'real_time_factor: must be >= 0 \(got -1.0\)'),
    ({'real_time_factor': float('nan')}, r'real_time_factor: must be >= 0 \(got nan\)'),
    ({'steps_per_tick': 0}, r'steps_per_tick: must be >= 1 \(got 0\)'),
    ({'max_catch_up': 0}, r'max_catch_up: must be >= 1 step \(got 0\)'),
])
def test_a_bad_pace_is_refused(arguments, message):
    with pytest.raises(ValueError, match=message):
        Pacer(**{'dt': DT, **arguments})
