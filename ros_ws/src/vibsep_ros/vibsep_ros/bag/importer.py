"""``vibsep bag import REC --channels MAP --out BAG``: a plant's recording as a twin's bag (no rclpy).

The recording (CSV or WAV, read through its channel map by :mod:`vibsep_core.recordings`, in
chunks: hours of it never held at once) becomes a rosbag2 MCAP bag with the twin's topics, so that
``vibsep replay``, ``vibsep rerun``, ``vibsep monitor`` / ``diagnose`` and a twin's ``--follow``
work on a measured machine as on a twin:

- ``<NS>/sensors/corner_<i>/imu`` (``sensor_msgs/msg/Imu``): one message per sample and sensor,
  ``header.stamp`` the sample's time on the recording's clock, ``frame_id`` the twin's sensor frame,
  ``linear_acceleration`` the specific force in the twin's sensor axes; no orientation
  (``orientation_covariance[0] = -1``) and no angular velocity (``angular_velocity_covariance[0]
  = -1``: not measured);
- ``<NS>/shafts/joint_states`` (``sensor_msgs/msg/JointState``, ``shaft_1``, ``shaft_2``) from a
  speed channel: one message per tachometer pulse (or per sample of an rpm channel), the angle and
  speed of shaft 1 (shaft 2 turns the other way), no effort. The bag reader interpolates the angle
  linearly between them, as the pulses' angle is, so the bag's figures are the recording's. Unless
  the map gives ``angle_at_pulse_rad``, the angle's offset is arbitrary (custom data
  ``vibsep.shaft_phase: arbitrary``); ``vibsep diagnose`` of such a bag takes the phase from the
  signals (the joint states end at the last pulse, before the window's end).

Receive times are the stamps (the recording's clock): a replay keeps the recording's timing.
Messages are serialized without rclpy: the Imu's fixed CDR layout packed with numpy for a whole
chunk at once, the JointState by ``mcap_ros2``'s serializer of the installed definition.
"""

import argparse
import itertools
import math
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic
from numpy.typing import NDArray

from vibsep_core.channel_map import ChannelMap, load_channel_map
from vibsep_core.exit_codes import EXIT_USAGE
from vibsep_core.recordings import Recording, iter_chunks
from vibsep_ros import interface
from vibsep_ros.bag.writer import BagWriter, QosProfile, message_definition

IMU_TYPE = 'sensor_msgs/msg/Imu'
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
#: The twin's offered QoS (``vibsep_ros.interface.profiles``: keep last 2500 for the sensors,
#: 1000 for the state streams, reliable, volatile), which a replay offers again.
SENSOR_QOS = QosProfile(depth=2500)
STATE_QOS = QosProfile(depth=1000)
#: Seconds of the recording read and written at a time.
CHUNK_S = 10.0
#: CDR little-endian encapsulation header.
_CDR_LE = b'\x00\x01\x00\x00'
#: Float64 fields of an Imu after its header: orientation (4), its covariance (9), angular
#: velocity (3), its covariance (9), linear acceleration (3), its covariance (9).
_IMU_DOUBLES = 37
_ACCELERATION = slice(25, 28)


#: The bag's chunks and flushes: an import is not a live recording that a crash may cut, so fewer,
#: larger chunks (each flush also rewrites and fsyncs ``metadata.yaml``).
WRITE_CHUNK_BYTES = 8 * 1024 * 1024
WRITE_FLUSH_S = 60.0

def _imu_prefix(frame_id: str) -> tuple[int, int]:
    """Byte offset of the float64 block in an Imu's CDR payload (after the encapsulation
    header), and the payload's size, for ``frame_id``."""
    text = len(frame_id.encode('utf-8')) + 1  # CDR strings carry their NUL
    end = 12 + text  # stamp (8 bytes), string length (4), string
    start = (end + 7) // 8 * 8  # float64 aligned to 8 from the payload's start
    return start, start + 8 * _IMU_DOUBLES


def imu_messages(stamps_ns: NDArray[np.int64], acceleration: NDArray[np.float64], frame_id: str) -> list[bytes]:
    """CDR bytes of one ``sensor_msgs/msg/Imu`` per sample.

    Parameters
    ----------
    stamps_ns : numpy.ndarray
        (n,), int64, ns >= 0: ``header.stamp``.
    acceleration : numpy.ndarray
        (n, 3), m/s^2: ``linear_acceleration``.
    frame_id : str

    Returns
    -------
    list of bytes
        Orientation the identity quaternion with ``orientation_covariance[0] = -1``, angular
        velocity zero with ``angular_velocity_covariance[0] = -1`` (neither measured),
        ``linear_acceleration_covariance`` zero (unknown).
    """
    count = stamps_ns.size
    start, size = _imu_prefix(frame_id)
    frame = frame_id.encode('utf-8') + b'\x00'
    head = np.zeros(start, dtype=np.uint8)
    head[8:12] = np.frombuffer(np.uint32(len(frame)).tobytes(), dtype=np.uint8)
    head[12:12 + len(frame)] = np.frombuffer(frame, dtype=np.uint8)
    payload = np.empty((count, 4 + size), dtype=np.uint8)
    payload[:, :4] = np.frombuffer(_CDR_LE, dtype=np.uint8)
    payload[:, 4:4 + start] = head
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    seconds, nanoseconds = np.divmod(stamps, 1_000_000_000)
    payload[:, 4:8] = seconds.astype('<i4').view(np.uint8).reshape(count, 4)
    payload[:, 8:12] = nanoseconds.astype('<u4').view(np.uint8).reshape(count, 4)
    doubles = np.zeros((count, _IMU_DOUBLES), dtype='<f8')
    doubles[:, 3] = 1.0  # orientation w
    doubles[:, 4] = -1.0  # orientation_covariance[0]: no orientation
    doubles[:, 16] = -1.0  # angular_velocity_covariance[0]: not measured
    doubles[:, _ACCELERATION] = acceleration
    payload[:, 4 + start:] = doubles.view(np.uint8).reshape(count, 8 * _IMU_DOUBLES)
    return [row.tobytes() for row in payload]


def joint_state_encoder() -> Callable[[dict[str, Any]], bytes]:
    """A serializer of ``sensor_msgs/msg/JointState`` from a dict of its fields."""
    encoders = serialize_dynamic(JOINT_STATE_TYPE, message_definition(JOINT_STATE_TYPE))
    encode = encoders[JOINT_STATE_TYPE]

    def joint_state(message: dict[str, Any]) -> bytes:
        return bytes(encode(message))

    return joint_state


def joint_state_message(encode: Callable[[dict[str, Any]], bytes], stamp_ns: int, angle: float,
                        speed: float) -> bytes:
    """CDR bytes of one JointState of shaft 1's ``angle`` (rad) and ``speed`` (rad/s), shaft 2
    turning the other way (:func:`vibsep_ros.interface.conversions.shaft_joint_values`), no
    effort (the torque is not measured)."""
    return encode({'header': {'stamp': {'sec': stamp_ns // 1_000_000_000, 'nanosec': stamp_ns % 1_000_000_000},
                              'frame_id': ''},
                   'name': list(interface.SHAFT_JOINTS), 'position': [angle, -angle],
                   'velocity': [speed, -speed], 'effort': []})


def import_recording(path: str | Path, channel_map: ChannelMap | str | Path, out: str | Path, *,
                     namespace: str = interface.DEFAULT_NAMESPACE, chunk_s: float = CHUNK_S) -> dict[str, int]:
    """Write a recording as a rosbag2 MCAP bag of the twin's topics.

    Parameters
    ----------
    path : str or Path
        The CSV or WAV recording.
    channel_map : ChannelMap or str or Path
    out : str or Path
        Bag directory to create (must not exist or be empty); removed again if the recording
        turns out bad part way.
    namespace : str
        The machine's namespace in the topic names.
    chunk_s : float
        Seconds read and written at a time.

    Returns
    -------
    dict
        Messages written per topic.

    Raises
    ------
    vibsep_core.channel_map.RecordingError
        A bad map or file (one line).
    ValueError
        ``out`` exists and is not empty.
    vibsep_ros.bag.writer.BagWriteError
        Writing failed.
    """
    if not isinstance(channel_map, ChannelMap):
        channel_map = load_channel_map(channel_map)
    out = Path(out)
    existed = out.exists()
    chunks = iter_chunks(path, channel_map, chunk_s)
    first = next(chunks)  # a bad map or header is found before the bag is created
    speed = channel_map.speed
    referenced = speed is not None and speed.kind == 'pulse' and speed.angle_at_pulse_rad is not None
    phase = 'none' if speed is None else 'referenced' if referenced else 'arbitrary'
    custom = {'vibsep.source': str(path), 'vibsep.channel_map': channel_map.source, 'vibsep.shaft_phase': phase}
    writer = BagWriter(out, fsync=False, custom_data=custom, chunk_size=WRITE_CHUNK_BYTES,
                       flush_interval=WRITE_FLUSH_S)
    try:
        with writer:
            _write(writer, first, chunks, namespace)
    except BaseException:
        if not existed:
            shutil.rmtree(out, ignore_errors=True)
        raise
    return {name: record.message_count for name, record in writer.topics.items()}


def _write(writer: BagWriter, first: Recording, chunks: Iterator[Recording], namespace: str) -> None:
    topics = [interface.resolve(namespace, interface.sensor_topic(name)) for name in first.names]
    frames = [interface.sensor_frame(name) for name in first.names]
    for topic in topics:
        writer.add_topic(topic, IMU_TYPE, [SENSOR_QOS])
    joints = interface.resolve(namespace, interface.JOINT_STATES)
    encode = joint_state_encoder()
    written = -1  # stamp of the last joint state written, ns
    pending: list[tuple[int, float, float]] = []  # joint states not yet written, in time order

    def take_shaft(chunk: Recording) -> None:
        nonlocal written
        shaft = chunk.shaft
        if shaft is None:
            return
        if joints not in writer.topics:
            writer.add_topic(joints, JOINT_STATE_TYPE, [STATE_QOS])
        # Consecutive chunks share a pulse or two: only those after the last one taken.
        newer = np.flatnonzero(shaft.stamps_ns > written)
        for k in newer:
            pending.append((int(shaft.stamps_ns[k]), float(shaft.angle[k]), float(shaft.speed[k])))
        if newer.size:
            written = pending[-1][0]

    for chunk in itertools.chain([first], chunks):
        take_shaft(chunk)
        messages = [imu_messages(chunk.stamps_ns, chunk.acceleration[:, index], frame)
                    for index, frame in enumerate(frames)]
        stamps = chunk.stamps_ns.tolist()
        for k, stamp in enumerate(stamps):
            while pending and pending[0][0] <= stamp:
                state = pending.pop(0)
                writer.write(joints, joint_state_message(encode, *state), state[0])
            for topic, per_sensor in zip(topics, messages, strict=True):
                writer.write(topic, per_sensor[k], stamp)
    for state in pending:
        writer.write(joints, joint_state_message(encode, *state), state[0])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vibsep bag import``."""
    parser.add_argument('recording', type=Path, metavar='REC', help='CSV or WAV recording of the machine')
    parser.add_argument('--channels', type=Path, required=True, metavar='MAP',
                        help='channel map (YAML): what each channel is (vibsep_core/doc/recordings.md)')
    parser.add_argument('--out', type=Path, required=True, metavar='BAG', help='bag directory to create')
    parser.add_argument('--namespace', default=interface.DEFAULT_NAMESPACE, metavar='NS',
                        help="the machine's namespace in the topic names (default %(default)s)")
    parser.add_argument('--chunk', type=float, default=CHUNK_S, metavar='S',
                        help='seconds of the recording read at a time (default %(default)s)')


def run(args: argparse.Namespace) -> int:
    """Run ``vibsep bag import`` with parsed ``args``; returns the exit code."""
    try:
        if not (math.isfinite(args.chunk) and args.chunk > 0):
            raise ValueError(f'--chunk: must be > 0 s (got {args.chunk:g})')
        counts = import_recording(args.recording, args.channels, args.out, namespace=args.namespace,
                                  chunk_s=args.chunk)
    except (ValueError, OSError) as error:
        print(f'vibsep bag import: {error}'.replace('\n', ' '), file=sys.stderr)
        return EXIT_USAGE
    print(f'{args.out}: ' + ', '.join(f'{topic} {count} messages' for topic, count in counts.items()))
    return 0
