"""``/diagnostics`` statuses of the twin's nodes, built in one place, and the level names.

Every node of the twin reports one ``diagnostic_msgs/DiagnosticStatus`` per period, named by
its fully qualified node name, ``hardware_id`` :data:`HARDWARE_ID` unless it reports on a
device of its own (the logger: its bag), values as strings (``diagnostic_msgs/KeyValue``).
"""

from collections.abc import Iterable, Mapping

from diagnostic_msgs.msg import (  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
    DiagnosticArray,
    DiagnosticStatus,
    KeyValue,
)

from vibsep_ros.interface.conversions import stamp_from_ns

HARDWARE_ID = 'vibsep'
OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE
#: ``DiagnosticStatus.level`` -> the name ROS tools show for it.
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


def status(name: str, level: bytes, message: str, values: Mapping[str, str] | None = None, *,
           hardware_id: str = HARDWARE_ID) -> DiagnosticStatus:
    """One ``DiagnosticStatus``.

    Parameters
    ----------
    name : str
        Who reports: a node's fully qualified name, or a part of what it watches.
    level : bytes
        :data:`OK`, :data:`WARN`, :data:`ERROR` or :data:`STALE`.
    message : str
        One line for people.
    values : mapping of str to str, optional
        Key-values in the order given.
    hardware_id : str
        The device reported on (default :data:`HARDWARE_ID`).
    """
    if level not in LEVEL_NAMES:
        raise ValueError(f'level: must be one of DiagnosticStatus {", ".join(LEVEL_NAMES.values())} (got {level!r})')
    result = DiagnosticStatus(name=name, hardware_id=hardware_id, level=level, message=message)
    result.values = [KeyValue(key=key, value=value) for key, value in (values or {}).items()]
    return result


def status_array(statuses: Iterable[DiagnosticStatus], stamp_ns: int | None = None) -> DiagnosticArray:
    """A ``DiagnosticArray`` of ``statuses``, stamped ``stamp_ns`` (ns of simulation time) if given."""
    array = DiagnosticArray(status=list(statuses))
    if stamp_ns is not None:
        array.header.stamp = stamp_from_ns(stamp_ns)
    return array
