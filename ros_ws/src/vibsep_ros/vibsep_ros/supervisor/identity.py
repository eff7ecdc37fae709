"""Who a supervised process is: its kind of node and its twin in a fleet (no rclpy).

``twin.sh`` names each process it starts after its node, with the twin's number in a fleet
(``simulator``, or ``simulator_1``, ``simulator_2`` ... with ``--fleet N``): the name it reports,
and the node its standby and restart are made for. :class:`NodeIdentity` keeps the two parts
apart, so that the supervisor never parses them back out of the name; :class:`Twin` is one twin
of the fleet and makes its nodes' identities.
"""

import dataclasses
import re
from pathlib import Path

#: The supervisor's report of a process it started, ``started NAME (pid N)``, with the nodes a
#: host holds after the pid (``started host (pid N: logger, simulator)``).
STARTED = re.compile(r'started (?P<name>\w+) \(pid (?P<pid>\d+)(?:: (?P<held>\w+(?:, \w+)*))?\)')


@dataclasses.dataclass(frozen=True)
class NodeIdentity:
    """One supervised process.

    Attributes
    ----------
    kind : str
        The node's executable: ``simulator``, ``motor``, ``logger``, ``visualizer``,
        ``monitor``, ``diagnosis``, or ``host`` for a host of several nodes.
    twin : int or None
        The twin's number in a fleet (1 .. N), None for the one twin of a run without
        ``--fleet``.
    """

    kind: str
    twin: int | None = None

    def __post_init__(self) -> None:
        if not self.kind or '/' in self.kind:
            raise ValueError(f'kind: must be a node executable name (got {self.kind!r})')
        if self.twin is not None and (isinstance(self.twin, bool) or not isinstance(self.twin, int)
                                      or self.twin < 1):
            raise ValueError(f'twin: must be a fleet number >= 1 or None (got {self.twin!r})')

    @property
    def name(self) -> str:
        """The name the supervisor reports: ``kind``, or ``kind_<twin>`` in a fleet."""
        return self.kind if self.twin is None else f'{self.kind}_{self.twin}'


@dataclasses.dataclass(frozen=True)
class Started:
    """One process the supervisor reported starting (see :data:`STARTED`).

    Attributes
    ----------
    name : str
        Its :attr:`NodeIdentity.name`.
    pid : int
        Its process id.
    held : tuple of str
        The nodes it holds if it is a host, else empty.
    """

    name: str
    pid: int
    held: tuple[str, ...] = ()

    def report(self) -> str:
        """The supervisor's line for this start, which :func:`started` reads back."""
        holding = f': {", ".join(self.held)}' if self.held else ''
        return f'started {self.name} (pid {self.pid}{holding})'

    def runs(self, node: str) -> bool:
        """Whether this process runs node ``node``: it is the node, or a host holding it."""
        return self.name == node or node in self.held


def started(log: str) -> list[Started]:
    """Every start the supervisor reported in ``log`` (its output), in order."""
    return [Started(match['name'], int(match['pid']), tuple(match['held'].split(', ')) if match['held'] else ())
            for match in STARTED.finditer(log)]


@dataclasses.dataclass(frozen=True)
class Twin:
    """One twin of a run.

    Attributes
    ----------
    number : int or None
        Its number in a fleet (1 .. N), None without ``--fleet``.
    namespace : str
        Its ROS namespace.
    out_dir : pathlib.Path
        Where its recordings go.
    publishes_clock : bool
        Whether its simulator publishes ``/clock`` (one per DDS domain).
    """

    number: int | None
    namespace: str
    out_dir: Path
    publishes_clock: bool

    def node(self, kind: str) -> NodeIdentity:
        """The identity of this twin's node ``kind``."""
        return NodeIdentity(kind, self.number)
