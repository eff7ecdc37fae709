"""A twin overloaded by busy processes on its core: it sheds optional output in the stated order,
says so on ``/diagnostics``, restores it when the load goes, and its bag loses nothing
unannounced. With its physics at ``SCHED_FIFO`` the physics keeps real time instead, and the
readers shed what is theirs."""

import itertools
import shutil
import subprocess
import sys

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from node_waits import in_new_thread
from twin_harness import Probe, Twin

from vibsep_ros import interface
from vibsep_ros.common import realtime, shedding
from vibsep_ros.common.status import ERROR, OK, WARN
from vibsep_ros.interface.conversions import ns_from_stamp

pytestmark = pytest.mark.twin  # starts a whole twin (twin.sh)

NAMESPACE = '/overload'
CORE = 0  # the twin and the busy processes share this core
SHED_TIMEOUT_S = 45.0
RESTORE_TIMEOUT_S = 40.0


def busy_process():
    """A Python process spinning on :data:`CORE` until killed."""
    return subprocess.Popen(
        [sys.executable, '-c', f'import os\nos.sched_setaffinity(0, {{{CORE}}})\nwhile True:\n    pass'],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)


def stop_busy(processes):
    """Kill the :func:`busy_process` ``processes`` and reap them."""
    for process in processes:
        process.kill()
        process.wait()


def shedding_reports(probe, node):
    """``(level, message, values)`` of each shedding status of ``node`` received, in order."""
    name = interface.resolve(NAMESPACE, f'{node}/shedding')
    return [(status.level, status.message, {kv.key: kv.value for kv in status.values})
            for array in probe.received[interface.DIAGNOSTICS] for status in array.status
            if status.name == name]


def shed_sequence(reports):
    """The distinct values of ``shed`` in the order they were reported."""
    sequence = []
    for _, _, values in reports:
        if not sequence or sequence[-1] != values['shed']:
            sequence.append(values['shed'])
    return sequence


def assert_one_step_at_a_time(sequence, steps):
    """Each value of ``shed`` is the first k of ``steps``, and the next one k +- 1."""
    levels = [0 if shed == 'none' else len(shed.split(', ')) for shed in sequence]
    assert all(shed == ('none' if k == 0 else ', '.join(steps[:k]))
               for shed, k in zip(sequence, levels, strict=True)), sequence
    assert all(abs(b - a) == 1 for a, b in itertools.pairwise(levels)), sequence
    return levels


def spin_until_reported(probe, predicate, timeout, what):
    """``probe.spin_until``, and on a time-out the shedding reports received so far: what the
    twin said is what tells a slow machine from a wrong shed."""
    try:
        probe.spin_until(predicate, timeout, what)
    except AssertionError as error:
        reports = [f'{node}: level {level} {message!r} shed {values["shed"]!r}'
                   for node in ('simulator', 'visualizer')
                   for level, message, values in shedding_reports(probe, node)]
        raise AssertionError('\n'.join([str(error), *reports[-30:]])) from None


def bag_contents(bag, decoded_topics):
    """``({topic: [publish ns]}, {topic: [(publish ns, message)]})`` of every split file of
    ``bag``: every message's publish time, and the messages of ``decoded_topics`` decoded."""
    times, decoded = {}, {}
    for path in sorted(bag.glob('*.mcap')):
        with open(path, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
                times.setdefault(channel.topic, []).append(message.publish_time)
        with open(path, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, message, value in reader.iter_decoded_messages(
                    topics=decoded_topics, log_time_order=False):
                decoded.setdefault(channel.topic, []).append((message.publish_time, value))
    return times, decoded


def realtime_refused():
    """Why this process may not give a thread ``SCHED_FIFO`` (None if it may): the twin's
    simulator asks for the same."""
    try:
        in_new_thread(lambda: realtime.set_priority(1), 10.0)
    except PermissionError as error:
        return str(error)
    return None


def assert_visualizer_shed_in_order_and_back(probe):
    """The visualizer's own steps, if its backlog made it shed: in their order and back.
    Returns the most it shed at once."""
    visualizer = shed_sequence(shedding_reports(probe, 'visualizer'))
    print('visualizer sheds:', ' -> '.join(visualizer))
    levels = assert_one_step_at_a_time(visualizer, shedding.VISUALIZER_SHEDS)
    assert levels[-1] == 0
    return max(levels)

def assert_nothing_lost_unannounced(summary, times, decoded):
    """Between the simulator's first and last recorded reports (of the bag's ``/diagnostics``
    in ``decoded``), every message it says it published is in the bag (publish times in
    ``times``) or counted lost in the summary."""
    name = interface.resolve(NAMESPACE, interface.SIMULATOR_NODE)
    reports = [(stamp, {kv.key: int(kv.value) for kv in status.values
                        if kv.key.startswith('published/')})
               for stamp, array in decoded[interface.DIAGNOSTICS]
               for status in array.status if status.name == name]
    (first_ns, first_counts), (last_ns, last_counts) = reports[1], reports[-1]
    unannounced = {}
    for key, count in last_counts.items():
        topic = interface.resolve(NAMESPACE, key[len('published/'):])
        if topic not in summary['topics'] or topic == interface.CLOCK:
            continue  # not recorded (another twin's /clock), or best effort
        published = count - first_counts[key]
        recorded = sum(1 for stamp in times.get(topic, []) if first_ns <= stamp < last_ns)
        lost = summary['topics'][topic]['lost']
        print(f'{topic}: published {published}, recorded {recorded}, lost {lost}')
        if published > recorded + lost:
            unannounced[topic] = published - recorded - lost
    assert unannounced == {}


class Overload:
    """A twin on :data:`CORE` with busy processes beside it, until they go and it has recovered.

    ``loaded(probe)`` says when the load has done what the test waits for; the busy processes
    then go and ``recovered(probe)`` says when the twin has restored its output. ``probe`` has
    every report received, ``out`` the twin's output folder.
    """

    def __init__(self, domain_id, tmp_path, options, busy_processes):
        self.out = tmp_path / 'run'
        self.twin = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--out', str(self.out),
                         *options, domain_id=domain_id, logger=True, rerun=True,
                         prefix=('taskset', '-c', str(CORE)))
        self.probe = Probe(domain_id, NAMESPACE)
        self.busy_processes = busy_processes

    def run(self, loaded, loaded_what, recovered, recovered_what):
        probe, busy = self.probe, []
        try:
            probe.wait_for_twin()
            # The nodes starting on one core can make the simulator shed for a moment already:
            # the load starts once every node runs and nothing is shed.
            spin_until_reported(probe, lambda: shedding_reports(probe, 'visualizer') and
                                shedding_reports(probe, 'simulator') and
                                shedding_reports(probe, 'simulator')[-1][2]['shed'] == 'none',
                                60.0, 'every node running, nothing shed')
            assert shedding_reports(probe, 'simulator')[-1][0] == OK
            busy = [busy_process() for _ in range(self.busy_processes)]
            spin_until_reported(probe, lambda: loaded(probe), SHED_TIMEOUT_S, loaded_what)
            stop_busy(busy)
            busy = []
            spin_until_reported(probe, lambda: recovered(probe), RESTORE_TIMEOUT_S, recovered_what)
        finally:
            stop_busy(busy)
            try:
                assert self.twin.stop() == 0, self.twin.log()
            finally:
                self.twin.kill()
                probe.close()


# The busy processes are each as hungry as it gets, in a session of its own: with the kernel's
# autogroups every session is one scheduling entity (busy processes of one session would count as
# one), and so is each of the twin's processes. Its share of the core is then its sessions in all.
@pytest.mark.skipif(shutil.which('taskset') is None, reason='needs taskset (util-linux)')
@pytest.mark.parametrize('layout, busy_processes', [
    ((), 6),  # the default, one process: 1 in 7 of the core
    (('--process-per-node',), 8),  # six: 6 in 14
], ids=['one process', 'process per node'])
def test_an_overloaded_twin_sheds_in_order_restores_and_loses_nothing_unannounced(
        domain_id, tmp_path, layout, busy_processes):
    overload = Overload(domain_id, tmp_path, layout, busy_processes)
    overload.run(lambda probe: shedding_reports(probe, 'simulator')[-1][2]['shed']
                 == ', '.join(shedding.SIMULATOR_SHEDS), 'the simulator to shed everything it can',
                 lambda probe: shedding_reports(probe, 'simulator')[-1][:2] == (OK, 'all output restored')
                 and shedding_reports(probe, 'visualizer')[-1][2]['shed'] == 'none', 'everything restored')
    probe, out, twin = overload.probe, overload.out, overload.twin

    simulator = shedding_reports(probe, 'simulator')
    # One step at a time in the stated order, all of them, then back the other way.
    levels = assert_one_step_at_a_time(shed_sequence(simulator), shedding.SIMULATOR_SHEDS)
    assert levels[0] == 0 and max(levels) == len(shedding.SIMULATOR_SHEDS) and levels[-1] == 0
    warned = [(level, message) for level, message, values in simulator if values['shed'] != 'none']
    assert all(level in (WARN, ERROR) for level, _ in warned)
    first = next(message for level, message in warned if level == WARN)
    assert first.startswith('shed markers: lag ') and 'above 0.05 s for 2 s' in first, first
    print('simulator:', *(message for _, message in warned[::3]), sep='\n  ')
    assert_visualizer_shed_in_order_and_back(probe)

    summary = yaml.safe_load((out / 'bag_summary.yaml').read_text())
    assert summary['status'] == 'ok'
    imu = interface.resolve(NAMESPACE, interface.sensor_topic('corner_1'))
    assert summary['topics'][imu]['shed_by_publisher'].startswith('IMU rate 100 Hz of 500 Hz')
    assert 'shed by the publisher: IMU rate 100 Hz of 500 Hz' in twin.log()
    times, decoded = bag_contents(out / 'bag', [interface.DIAGNOSTICS, imu])
    # Recorded at the lower rate while it was shed: 10 ms between IMU samples, 2 ms otherwise.
    stamps = [ns_from_stamp(message.header.stamp) for _, message in decoded[imu]]
    spacings = {round((b - a) * 1e-6) for a, b in itertools.pairwise(stamps)}
    print(f'IMU stamp spacings in the bag, ms: {sorted(spacings)}')
    assert {2, 10} <= spacings
    assert_nothing_lost_unannounced(summary, times, decoded)


# With the physics at SCHED_FIFO (twin.sh --realtime-priority, what the README recommends for
# fleets) the busy processes take the core from the readers, not from the physics: it keeps real
# time and sheds nothing, the visualizer sheds its own output, and the bag still loses nothing
# unannounced. Eight busy processes: a ninth of the core for the readers, which is too little.
@pytest.mark.skipif(shutil.which('taskset') is None, reason='needs taskset (util-linux)')
def test_an_overloaded_twin_with_realtime_physics_keeps_time_and_loses_nothing_unannounced(
        domain_id, tmp_path):
    refused = realtime_refused()
    if refused is not None:
        pytest.skip(f'SCHED_FIFO refused here: {refused}')
    overload = Overload(domain_id, tmp_path, ('--realtime-priority', str(realtime.RECOMMENDED_PRIORITY)), 8)
    overload.run(lambda probe: shedding_reports(probe, 'visualizer')[-1][2]['shed'] != 'none',
                 'the visualizer to shed',
                 lambda probe: shedding_reports(probe, 'visualizer')[-1][2]['shed'] == 'none',
                 'the visualizer to restore')
    probe, out = overload.probe, overload.out

    name = interface.resolve(NAMESPACE, interface.SIMULATOR_NODE)
    reports = [{kv.key: kv.value for kv in status.values}
               for array in probe.received[interface.DIAGNOSTICS] for status in array.status
               if status.name == name]
    assert {report['scheduling'] for report in reports} == {f'SCHED_FIFO {realtime.RECOMMENDED_PRIORITY}'}
    worst_lags_ms = [float(report['worst_lag_ms']) for report in reports]
    print(f'simulator: worst lag per report {min(worst_lags_ms)}-{max(worst_lags_ms)} ms, '
          f'real-time factor {min(float(r["real_time_factor_achieved"]) for r in reports)}-'
          f'{max(float(r["real_time_factor_achieved"]) for r in reports)}')
    # Real time throughout: never a lag long enough to shed, never one dropped.
    assert shed_sequence(shedding_reports(probe, 'simulator')) == ['none']
    assert reports[-1]['overruns'] == '0'
    assert assert_visualizer_shed_in_order_and_back(probe) >= 1

    summary = yaml.safe_load((out / 'bag_summary.yaml').read_text())
    assert summary['status'] == 'ok'
    times, decoded = bag_contents(out / 'bag', [interface.DIAGNOSTICS])
    assert_nothing_lost_unannounced(summary, times, decoded)
