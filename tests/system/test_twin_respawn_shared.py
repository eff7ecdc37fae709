"""twin.sh --shared --respawn: SIGKILL of the host that holds a twin's readers.

The host (logger, visualizer, monitor) is restarted as one process. Its logger continues the
same bag with a new split file, losing at most the last second before the kill, as a logger of
its own process does; its visualizer continues the ``.rrd`` segments with the next number and
leaves the killed one's segment as it was.
"""

import os
import signal
import subprocess

import pytest
from rerun.chunk import RrdReader
from twin_harness import Probe, Twin, assert_bag_continued_losing_at_most, stamp_ns

from vibsep_ros import interface
from vibsep_ros.viz.scene import FRAME_COORDINATES

pytestmark = pytest.mark.twin  # every test here starts whole twins (twin.sh)

NAMESPACE = '/respawn_shared'
POSE_TOPIC = interface.resolve(NAMESPACE, interface.FRAME_POSE)
LOGGER_LOSS_S = 1.0  # the bound for a killed logger
# Poses (5 s) shown and recorded before the kill: more than a restarted node has counted by
# its first report, which tells its reports from the killed one's.
SHOWN_BEFORE_KILL = 1000


# The killed visualizer never wrote its segment's footer: the reader says so, and scans it.
@pytest.mark.filterwarnings('ignore:RRD file has no footer')
def test_killed_host_continues_the_bag_and_the_rrd_segments(domain_id, tmp_path):
    out = tmp_path / 'rec'
    process = Twin(tmp_path / 'twin.log', '--namespace', NAMESPACE, '--shared', '--respawn',
                   '--no-sensors', '--speed', '60', '--out', str(out), domain_id=domain_id,
                   logger=True, rerun=True)
    probe = Probe(domain_id, NAMESPACE)
    try:
        probe.wait_for_twin()
        shown, recorded = f'shown/{interface.FRAME_POSE}', f'received {POSE_TOPIC}'
        probe.spin_until(lambda: probe.count('visualizer', shown) > SHOWN_BEFORE_KILL
                         and probe.count('logger', recorded) > SHOWN_BEFORE_KILL, 60.0,
                         'the hosted visualizer showing and the logger recording poses')
        pid = process.newest_pid('host')
        os.kill(pid, signal.SIGKILL)
        killed_stamp = stamp_ns(probe.received[interface.FRAME_POSE][-1].header.stamp)
        process.newest_pid('host', after=pid)
        assert f'host exited with code {-signal.SIGKILL}' in process.log()
        probe.clear()
        probe.spin_until(
            lambda: probe.count_since_restart('logger', recorded, SHOWN_BEFORE_KILL) > 200
            and probe.count_since_restart('visualizer', shown, SHOWN_BEFORE_KILL) > 200, 60.0,
            'the restarted host recording and showing')
        assert process.stop() == 0, process.log()
    finally:
        probe.close()
        process.kill()
    assert 'append:=true' in process.log()

    assert_bag_continued_losing_at_most(out / 'bag', POSE_TOPIC, killed_stamp, LOGGER_LOSS_S)

    segments = sorted(p.name for p in out.glob('*.rrd'))
    assert segments == ['twin_0000.rrd', 'twin_0001.rrd'], segments
    # The killed visualizer's segment is its own, as it left it: the frame's coordinates up to
    # the kill (the last chunks it had not flushed are gone with it).
    plotted = f'/plots/coordinates/{FRAME_COORDINATES[0]}'
    killed = [chunk for chunk in RrdReader(out / 'twin_0000.rrd').stream()
              if chunk.entity_path == plotted and not chunk.is_static]
    assert killed, 'no frame coordinates in the killed segment'
    verified = subprocess.run(['rerun', 'rrd', 'verify', str(out / 'twin_0001.rrd')],
                              capture_output=True, text=True, timeout=120)
    assert verified.returncode == 0, verified.stderr
