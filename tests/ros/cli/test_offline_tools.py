"""The offline tools run from ``.venv/bin/vibsep`` with nothing sourced and load no rclpy.

A user with a bag on a laptop runs ``vibsep monitor``, ``diagnose``, ``rerun`` and ``bag
repair`` (and with a plant's recording ``monitor --channels``, ``--every`` and ``bag import``)
without the ROS environment: each runs here in an environment that holds only
``PATH`` and ``HOME`` (no ``LD_LIBRARY_PATH``, ``AMENT_PREFIX_PATH`` or ``PYTHONPATH``), on a
bag written by rosbags (an independent writer), and the modules it loaded hold no rclpy.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from vibsep_core import integrate, sensors
from vibsep_core.params import load_params
from vibsep_ros import interface

VIBSEP = Path(sys.executable).with_name('vibsep')
RUN_S = 24.0  # the diagnosis needs a steady window of 20 s
#: Runs a vibsep subcommand and prints, last, the rclpy modules it loaded.
PROBE = ('import runpy, sys\n'
         'sys.argv = ["vibsep", *sys.argv[1:]]\n'
         'try:\n'
         '    runpy.run_module("vibsep_core.cli", run_name="__main__")\n'
         'except SystemExit as stop:\n'
         '    code = stop.code\n'
         'print(sorted(m for m in sys.modules if m.split(".")[0] in ("rclpy", "rmw")), file=sys.stderr)\n'
         'sys.exit(code)\n')


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """24 s of the four corner IMUs and the joint states of the paper's machine, by rosbags."""
    params = load_params()
    run = integrate.simulate(params, RUN_S)
    sensor_set = sensors.SensorSet.corners(params)
    samples = sensors.read_trajectory(sensor_set, run)
    stamps = np.round(samples.index * 1e9 / samples.rate).astype(np.int64)
    ticks = run.t * sensor_set.rate
    on_sample = np.abs(ticks - np.round(ticks)) < 1e-6
    angle, speed = run.q[on_sample, 6], run.qd[on_sample, 6]
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {name: store.types[name] for name in (
        'sensor_msgs/msg/Imu', 'sensor_msgs/msg/JointState', 'std_msgs/msg/Header',
        'builtin_interfaces/msg/Time', 'geometry_msgs/msg/Quaternion', 'geometry_msgs/msg/Vector3')}
    Imu, JointState, Header, Time, Quaternion, Vector3 = types.values()
    path = tmp_path_factory.mktemp('offline') / 'bag'
    namespace = interface.DEFAULT_NAMESPACE
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        imus = [writer.add_connection(interface.resolve(namespace, interface.sensor_topic(name)),
                                      Imu.__msgtype__, typestore=store) for name in samples.names]
        joints = writer.add_connection(interface.resolve(namespace, interface.JOINT_STATES),
                                       JointState.__msgtype__, typestore=store)
        no_orientation = np.zeros(9)
        no_orientation[0] = -1.0
        for k, stamp in enumerate(stamps):
            header = Header(stamp=Time(sec=int(stamp) // 10**9, nanosec=int(stamp) % 10**9), frame_id='')
            for sensor, connection in enumerate(imus):
                message = Imu(header=header, orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                              orientation_covariance=no_orientation,
                              angular_velocity=Vector3(*map(float, samples.angular_velocity[k, sensor])),
                              angular_velocity_covariance=np.zeros(9),
                              linear_acceleration=Vector3(*map(float, samples.linear_acceleration[k, sensor])),
                              linear_acceleration_covariance=np.zeros(9))
                writer.write(connection, int(stamp), store.serialize_cdr(message, Imu.__msgtype__))
            state = JointState(header=header, name=list(interface.SHAFT_JOINTS),
                               position=np.array([angle[k], -angle[k]]), velocity=np.array([speed[k], -speed[k]]),
                               effort=np.zeros(2))
            writer.write(joints, int(stamp), store.serialize_cdr(state, JointState.__msgtype__))
    return path


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    """A CSV recording with a tach and its channel map (test_recording_cli's)."""
    import imu_signals
    from test_recording_cli import write_recording

    return write_recording(tmp_path_factory.mktemp('plant'), imu_signals.signals(), 'csv')


def run_unsourced(*args):
    """``.venv/bin/python`` running ``vibsep ARGS`` in an environment of PATH and HOME only."""
    environment = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/root')}
    result = subprocess.run([str(VIBSEP.with_name('python')), '-c', PROBE, *args], env=environment,
                            capture_output=True, text=True, timeout=300, check=False)
    loaded = result.stderr.strip().splitlines()[-1] if result.stderr.strip() else ''
    return result, loaded


def test_the_entry_point_runs_the_cli_module():
    """The probe runs vibsep_core.cli as the installed script does."""
    assert 'from vibsep_core.cli import main' in VIBSEP.read_text()


@pytest.mark.parametrize('args, check', [
    (['monitor', '{bag}', '--json'],
     lambda out, bag: set(json.loads(out)['sensors']) == set(interface.DEFAULT_SENSOR_NAMES)),
    (['diagnose', '{bag}', '--json'], lambda out, bag: len(json.loads(out)['spring_stiffness_factors']) == 4),
    (['rerun', '{bag}', '-o', '{bag}.rrd'], lambda out, bag: Path(f'{bag}.rrd').stat().st_size > 0),
    (['bag', 'repair', '{bag}'], lambda out, bag: (bag / 'metadata.yaml').is_file()),
], ids=['monitor', 'diagnose', 'rerun', 'bag-repair'])
def test_an_offline_tool_runs_without_the_ros_environment(bag, args, check):
    result, loaded = run_unsourced(*[arg.format(bag=bag) for arg in args])
    assert result.returncode == 0, result.stdout + result.stderr
    assert check(result.stdout, bag), result.stdout
    assert loaded == '[]', f'{args[0]} loaded {loaded}'


@pytest.mark.parametrize('args, check', [
    (['monitor', '{rec}', '--channels', '{map}', '--json'],
     lambda out, rec: json.loads(out)['window']['speed_source'] == 'shafts/joint_states'),
    (['monitor', '{rec}', '--channels', '{map}', '--every', '1', '--json', '--plot', '{rec}.svg'],
     lambda out, rec: len(out.splitlines()) == 4 and Path(f'{rec}.svg').is_file()),
    (['bag', 'import', '{rec}', '--channels', '{map}', '--out', '{rec}.bag'],
     lambda out, rec: Path(f'{rec}.bag', 'metadata.yaml').is_file()),
], ids=['monitor-recording', 'monitor-every', 'bag-import'])
def test_the_recording_tools_run_without_the_ros_environment(recording, args, check):
    path, channel_map = recording
    result, loaded = run_unsourced(*[arg.format(rec=path, map=channel_map) for arg in args])
    assert result.returncode == 0, result.stdout + result.stderr
    assert check(result.stdout, path), result.stdout
    assert loaded == '[]', f'{args[0]} loaded {loaded}'
