"""The shedding controller against a fake clock, and the simulator's lag signal from its Pacer."""

import math

import pytest

from vibsep_ros.common.pacing import Pacer
from vibsep_ros.common.shedding import (
    IMU_RATE,
    MARKERS,
    PLOTS,
    SHED_ORDER,
    SIMULATOR_SHEDS,
    THREE_D_VIEW,
    VISUALIZER_SHEDS,
    Decimator,
    Shedding,
    SheddingSettings,
    shed_key,
    shed_rate_note,
)
from vibsep_ros.common.status import ERROR, OK, WARN

TICK = 2.0 ** -6  # s between the load samples (about the simulator's tick), binary-exact
SETTINGS = SheddingSettings(high=0.05, low=0.01, shed_after=2.0, restore_after=5.0, smoothing=0.0)


def feed(controller, start, duration, load, period=TICK):
    """Feed ``load`` every ``period`` s from ``start`` for ``duration`` s: (end time, events)."""
    events = []
    steps = round(duration / period)
    for index in range(1, steps + 1):
        event = controller.update(start + index * period, load)
        if event is not None:
            events.append(event)
    return start + steps * period, events


def test_the_nodes_own_the_order_between_them():
    assert sorted(VISUALIZER_SHEDS + SIMULATOR_SHEDS, key=SHED_ORDER.index) == list(SHED_ORDER)
    assert SHED_ORDER == (THREE_D_VIEW, MARKERS, PLOTS, IMU_RATE)


def test_sheds_one_step_per_hold_in_order_and_restores_in_reverse():
    controller = Shedding(SHED_ORDER, SETTINGS)
    now, events = feed(controller, 0.0, 1.0, 0.0)
    assert events == [] and controller.level == 0
    # High from t = 1 s: a step every shed_after s, then nothing more to shed.
    now, events = feed(controller, now, 11.0, 0.2)
    assert [e.step for e in events] == list(SHED_ORDER)
    assert all(e.shed for e in events)
    # Each shed a hold (2 s) after the previous one, the first 2 s after the first high sample.
    assert [e.time for e in events] == pytest.approx([3.0 + TICK, 5.0 + TICK, 7.0 + TICK,
                                                      9.0 + TICK], abs=1e-9)
    assert controller.exhausted  # everything shed and still high a hold later
    # Low: one restore every restore_after s, the last shed first.
    now, events = feed(controller, now, 21.0, 0.0)
    assert [e.step for e in events] == list(reversed(SHED_ORDER))
    assert not any(e.shed for e in events)
    assert [e.time - 12.0 - TICK for e in events] == pytest.approx([5.0, 10.0, 15.0, 20.0], abs=1e-9)
    assert controller.level == 0 and not controller.exhausted


@pytest.mark.parametrize('load', [0.02, 0.049])
def test_a_load_between_low_and_high_neither_sheds_from_low_nor_restores_from_high(load):
    controller = Shedding(SIMULATOR_SHEDS, SETTINGS)
    _, events = feed(controller, 0.0, 10.0, load)
    assert events == []  # never high: nothing shed
    controller = Shedding(SIMULATOR_SHEDS, SETTINGS)
    now, _ = feed(controller, 0.0, 2.1, 0.2)
    assert controller.shed == (MARKERS,)
    now, events = feed(controller, now, 20.0, load)
    # Still high (hysteresis: above low): the next step is shed, none restored.
    assert [e.step for e in events] == [IMU_RATE]


def test_a_short_spike_sheds_nothing_and_a_short_dip_restores_nothing():
    controller = Shedding(VISUALIZER_SHEDS, SETTINGS)
    now, events = feed(controller, 0.0, 1.9, 0.2)
    now, more = feed(controller, now, 0.1, 0.0)  # low before the hold was over
    now, more2 = feed(controller, now, 1.9, 0.2)  # the hold starts again
    assert events + more + more2 == []
    now, events = feed(controller, now, 0.2, 0.2)
    assert [e.step for e in events] == [THREE_D_VIEW]
    now, events = feed(controller, now, 4.0, 0.0)  # low, shorter than restore_after
    now, more = feed(controller, now, 0.1, 0.2)
    assert events + more == [] and controller.shed == (THREE_D_VIEW,)


def test_smoothing_is_the_exponential_average_of_the_load():
    tau = 0.5
    controller = Shedding(SIMULATOR_SHEDS, SheddingSettings(high=0.05, low=0.01, smoothing=tau))
    controller.update(0.0, 0.0)
    feed(controller, 0.0, 1.0, 1.0)
    # The step response of a first-order lag, sampled: 1 - exp(-t / tau).
    assert controller.load == pytest.approx(1.0 - math.exp(-1.0 / tau), rel=1e-9)


def test_statuses_name_what_is_shed_and_why_and_the_restore():
    controller = Shedding(SIMULATOR_SHEDS, SETTINGS)
    level, message, values = controller.report()
    assert (level, message) == (OK, 'nothing shed')
    now, _ = feed(controller, 0.0, 2.1, 0.08)
    level, message, values = controller.report(real_time_factor=0.97)
    assert level == WARN
    assert message == 'shed markers: lag 0.08 s above 0.05 s for 2 s; now 0.08 s, real-time factor 0.970'
    assert values['shed'] == 'markers' and values['lag_s'] == '0.0800'
    now, _ = feed(controller, now, 2.1, 0.08)
    now, _ = feed(controller, now, 2.1, 0.08)
    level, message, _ = controller.report(real_time_factor=0.8)
    assert level == ERROR
    assert 'cannot keep up with everything optional shed (markers, IMU rate)' in message
    assert 'real-time factor 0.800' in message and 'the physics is never shed' in message
    feed(controller, now, 10.1, 0.0)
    status = controller.status('/vibsep/simulator/shedding', values={shed_key('sensors/a/imu'): 'x'})
    assert (status.level, status.message) == (OK, 'all output restored')
    assert {v.key: v.value for v in status.values}['shed/sensors/a/imu'] == 'x'


def test_the_shed_names_the_load_that_caused_it_not_the_load_at_that_moment():
    controller = Shedding(SIMULATOR_SHEDS, SETTINGS)
    now, _ = feed(controller, 0.0, 0.5, 0.3)  # above high: high from here
    now, events = feed(controller, now, 1.6, 0.03)  # in the band, still high: shed at 2 s
    assert [e.step for e in events] == [MARKERS] and events[0].load == 0.03
    _, message, _ = controller.report()
    assert message.startswith('shed markers: lag 0.3 s above 0.05 s for 2 s; now 0.03 s'), message
    # Restored, then a new rise that stays in the band sheds nothing, and the next one is its own.
    now, _ = feed(controller, now, 5.1, 0.0)
    assert controller.level == 0
    now, _ = feed(controller, now, 0.1, 0.06)
    now, events = feed(controller, now, 2.0, 0.02)
    assert [e.step for e in events] == [MARKERS]
    assert controller.report()[1].startswith('shed markers: lag 0.06 s above'), controller.report()[1]


@pytest.mark.parametrize(('field', 'kwargs'), [
    ('low', {'high': 1.0, 'low': -1.0}),
    ('high', {'high': 0.1, 'low': 0.1}),
    ('high', {'high': math.nan, 'low': 0.1}),
    ('shed_after', {'high': 1.0, 'low': 0.1, 'shed_after': 0.0}),
    ('restore_after', {'high': 1.0, 'low': 0.1, 'shed_after': 2.0, 'restore_after': 1.0}),
    ('smoothing', {'high': 1.0, 'low': 0.1, 'smoothing': -1.0}),
])
def test_bad_settings_name_the_field(field, kwargs):
    with pytest.raises(ValueError, match=f'^{field}: must'):
        SheddingSettings(**kwargs)


@pytest.mark.parametrize('steps', [(), (MARKERS, THREE_D_VIEW), ('physics',), (PLOTS, PLOTS)])
def test_steps_must_follow_the_order(steps):
    with pytest.raises(ValueError, match=r'^steps: must'):
        Shedding(steps, SETTINGS)


def test_a_nan_load_is_refused():
    with pytest.raises(ValueError, match=r'^load: must be >= 0'):
        Shedding(SHED_ORDER, SETTINGS).update(0.0, math.nan)


def test_the_pacer_lag_is_the_lateness_beyond_one_tick():
    clock = [10.0]
    dt, per_tick, rtf = 2.0 ** -10, 20, 0.5
    pacer = Pacer(dt, real_time_factor=rtf, steps_per_tick=per_tick, clock=lambda: clock[0])
    pacer.tick(0)
    assert pacer.lag_s == 0.0
    # 50 steps due (100 wall-clock periods of dt at RTF 0.5): 30 beyond one tick.
    clock[0] += 50 * dt / rtf
    pacer.tick(0)
    assert pacer.lag_s == pytest.approx(30 * dt / rtf, rel=1e-12)
    clock[0] += per_tick * dt / rtf  # on time
    pacer.tick(50)
    assert pacer.lag_s == 0.0


def test_a_decimator_keeps_one_in_divisor_per_stream():
    keep = Decimator(4)
    kept = [keep.keep('a') for _ in range(12)]
    assert kept == [True, False, False, False] * 3
    assert keep.keep('b')  # each stream counted alone
    with pytest.raises(ValueError, match=r'^divisor: must be >= 1'):
        Decimator(0)


def test_the_shed_rate_note_says_the_rate_published():
    assert shed_rate_note(IMU_RATE, 500.0) == 'IMU rate 100 Hz of 500 Hz'
