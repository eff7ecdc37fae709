"""Messages published as their CDR bytes, rewritten in place where they change, and read from them.

rclpy converts a message object to C and serializes it on every ``publish``; for the
simulator's ``Imu`` that cost about 10 us of the 34 us a publish to one reading process took on
this project's 2-core machine, at 3200 messages a second per twin. A message whose layout does
not change between publishes (fixed strings and sequence lengths: a header with a fixed frame,
fixed-size arrays) has its stamp and its float64 fields at fixed offsets of its serialization,
so :class:`PatchedMessage` serializes it once and rewrites only those bytes; ``publish`` takes
the bytes as they are (``Publisher.publish`` accepts serialized messages). They deserialize to
the message ``serialize_message`` would have serialized (tested field by field); only the
alignment padding may hold other bytes, which Fast CDR leaves unwritten anyway.

The other way, :func:`pose_stamped_values` and :func:`pose_array_positions` (on
:func:`header_stamp_and_end` and :func:`aligned`) read the numbers of
a serialized ``PoseStamped`` and ``PoseArray`` without building the message: rclpy's
deserialization makes three Python objects per pose, and the visualizer takes 200 of each
a second.
"""

import copy
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np
from rclpy.serialization import serialize_message

_STAMP = struct.Struct('<iI')  # builtin_interfaces/Time: int32 sec, uint32 nanosec
#: Little-endian plain CDR (XCDR1), as every Jazzy rmw serializes by default.
CDR_LITTLE_ENDIAN = b'\x00\x01'
_UINT32 = struct.Struct('<I')
_POSE = struct.Struct('<7d')  # geometry_msgs/Pose: position x, y, z, orientation x, y, z, w
#: Bytes of the encapsulation header; CDR aligns each field relative to its end.
_ENCAPSULATION = 4
# Values whose bytes occur nowhere else in a serialization (each is checked to occur once).
_SENTINEL_SEC, _SENTINEL_NANOSEC = 0x5EC0_5EC1, 987_654_321
_SENTINEL_BASE = -1.234567890123e+300


def _parent_and_key(message: Any, path: str) -> tuple[Any, str]:
    *parents, last = path.split('.')
    for part in parents:
        message = message[int(part)] if part.isdigit() else getattr(message, part)
    return message, last


def _get(message: Any, path: str) -> Any:
    parent, key = _parent_and_key(message, path)
    return parent[int(key)] if key.isdigit() else getattr(parent, key)


def _set(message: Any, path: str, value: float) -> None:
    parent, key = _parent_and_key(message, path)
    if key.isdigit():
        parent[int(key)] = value
    else:
        setattr(parent, key, value)


def _offset(data: bytes, pattern: bytes, what: str) -> int:
    if data.count(pattern) != 1:
        raise ValueError(f'{what}: must occur once in the serialized message '
                         f'(found {data.count(pattern)} times)')
    return data.index(pattern)


class PatchedMessage:
    """The CDR serialization of ``message`` with its stamp and float64 ``fields`` rewritten.

    Parameters
    ----------
    message : ROS message
        Every field as it is to be published except the stamp and ``fields``; strings and
        sequence lengths must stay as they are.
    fields : sequence of str
        Dotted paths of float64 fields (``'linear_acceleration.x'``, ``'position.0'`` for an
        element of a sequence, ``'poses.3.orientation.w'``), in the order :meth:`fill` takes
        their values.
    stamp : str or sequence of str
        Dotted path of the ``builtin_interfaces/Time`` to rewrite (default ``'header.stamp'``),
        or several (``'markers.0.header.stamp'``, ...), all given the same time.

    Raises
    ------
    ValueError
        If the serialization is not little-endian CDR, or a field or the stamp cannot be told
        apart in it.
    """

    def __init__(self, message: Any, fields: Sequence[str],
                 stamp: str | Sequence[str] = 'header.stamp') -> None:
        stamps = [stamp] if isinstance(stamp, str) else list(stamp)
        probe = copy.deepcopy(message)
        for index, path in enumerate(stamps):
            stamp_message = _get(probe, path)
            stamp_message.sec, stamp_message.nanosec = _SENTINEL_SEC + index, _SENTINEL_NANOSEC
        sentinels = [_SENTINEL_BASE * (1.0 + 1e-3 * index) for index in range(len(fields))]
        for path, value in zip(fields, sentinels, strict=True):
            _set(probe, path, value)
        data = serialize_message(probe)
        if data[:2] != CDR_LITTLE_ENDIAN:
            raise ValueError(f'serialization: must be little-endian CDR (header {data[:4].hex()})')
        self._stamp_offsets = [_offset(data, _STAMP.pack(_SENTINEL_SEC + index, _SENTINEL_NANOSEC),
                                       path) for index, path in enumerate(stamps)]
        offsets = [_offset(data, struct.pack('<d', value), path)
                   for path, value in zip(fields, sentinels, strict=True)]
        # Runs of fields next to each other in the bytes, each written by one pack_into:
        # (byte offset, Struct, first value index, end value index).
        self._runs: list[tuple[int, struct.Struct, int, int]] = []
        start = 0
        for index in range(1, len(offsets) + 1):
            if index == len(offsets) or offsets[index] != offsets[index - 1] + 8:
                self._runs.append((offsets[start], struct.Struct(f'<{index - start}d'),
                                   start, index))
                start = index
        self._buffer = bytearray(serialize_message(message))

    def fill(self, sec: int, nanosec: int, values: Sequence[float] = ()) -> bytes:
        """The message's bytes with stamp ``sec``, ``nanosec`` and ``values`` of the fields."""
        buffer = self._buffer
        for offset in self._stamp_offsets:
            _STAMP.pack_into(buffer, offset, sec, nanosec)
        for offset, layout, start, end in self._runs:
            layout.pack_into(buffer, offset, *values[start:end])
        return bytes(buffer)


def aligned(offset: int, size: int) -> int:
    """``offset`` rounded up to a multiple of ``size`` counted from the end of the encapsulation."""
    return _ENCAPSULATION + (offset - _ENCAPSULATION + size - 1) // size * size


def header_stamp_and_end(data: bytes) -> tuple[int, int]:
    """The stamp (ns) of a serialized message that begins with a ``std_msgs/Header``, and the
    offset after its ``frame_id``."""
    if data[:2] != CDR_LITTLE_ENDIAN:
        raise ValueError(f'serialization: must be little-endian CDR (header {data[:4].hex()})')
    sec, nanosec = _STAMP.unpack_from(data, _ENCAPSULATION)
    (length,) = _UINT32.unpack_from(data, _ENCAPSULATION + _STAMP.size)
    return sec * 1_000_000_000 + nanosec, _ENCAPSULATION + _STAMP.size + _UINT32.size + length


def pose_stamped_values(data: bytes) -> tuple[int, tuple[float, ...]]:
    """Stamp (ns) and ``(x, y, z, qx, qy, qz, qw)`` of a serialized ``geometry_msgs/PoseStamped``."""
    stamp_ns, end = header_stamp_and_end(data)
    return stamp_ns, _POSE.unpack_from(data, aligned(end, 8))


def pose_array_positions(data: bytes) -> tuple[int, np.ndarray]:
    """Stamp (ns) and the positions, shape (n, 3) in m, of a serialized ``geometry_msgs/PoseArray``."""
    stamp_ns, end = header_stamp_and_end(data)
    offset = aligned(end, _UINT32.size)
    (count,) = _UINT32.unpack_from(data, offset)
    if count == 0:
        return stamp_ns, np.empty((0, 3))
    poses = np.frombuffer(data, dtype='<f8', count=7 * count, offset=aligned(offset + _UINT32.size, 8))
    return stamp_ns, poses.reshape(count, 7)[:, :3]
