"""When the supervisor restarts a node that died: exponential backoff with a cap and a reset.

Plain Python (no rclpy): the supervisor asks :class:`Backoff` for the delay before each restart
and tells it when the node started and died. A node that keeps dying right after its start is
restarted ever later (``initial_delay``, doubled per consecutive failure, at most
``max_delay``); one that ran ``stable_period`` before dying counts as a first failure again.

The settings come from ``twin.sh --respawn`` and the ``supervisor`` section of the ROS
parameter file the nodes get (:func:`settings_from_params_file`)::

    /**/supervisor:
      ros__parameters:
        respawn: true
        respawn_initial_delay: 0.2   # s
        respawn_max_delay: 30.0      # s
        respawn_stable_period: 60.0  # s
"""

import dataclasses
import math
import os
from typing import Any

import yaml

SECTION = 'supervisor'


@dataclasses.dataclass(frozen=True)
class RespawnSettings:
    """Whether and how fast dead nodes are restarted (times in wall-clock s)."""

    enabled: bool = False
    initial_delay: float = 0.2
    max_delay: float = 30.0
    stable_period: float = 60.0

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f'respawn: must be true or false (got {self.enabled!r})')
        for name in ('initial_delay', 'max_delay', 'stable_period'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or not 0.0 <= value <= 3600.0:
                raise ValueError(f'respawn_{name}: must be a number in [0, 3600] s '
                                 f'(got {value!r})')
        if self.max_delay < self.initial_delay:
            raise ValueError(f'respawn_max_delay: must be >= respawn_initial_delay '
                             f'{self.initial_delay:g} s (got {self.max_delay:g})')


def settings_from_params_file(path: str | os.PathLike[str]) -> RespawnSettings:
    """The :class:`RespawnSettings` of a ROS parameter file's ``supervisor`` section.

    A node-name key matches the section as ROS matches node names in parameter files:
    ``supervisor``, ``/**/supervisor``, ``/**``, or ``/<namespace>/supervisor``; later keys
    override earlier ones. Missing keys keep the defaults.

    Raises
    ------
    ValueError
        The file is not YAML, or a ``respawn*`` value is of the wrong type or out of range
        (the message names the key).
    OSError
        The file cannot be read.
    """
    with open(path, encoding='utf-8') as stream:
        try:
            document = yaml.safe_load(stream)
        except yaml.YAMLError as error:
            raise ValueError(f'{path}: not a YAML parameter file ({error})') from None
    values: dict[str, Any] = {}
    if isinstance(document, dict):
        for key, section in document.items():
            name = str(key).rstrip('/')
            if not (name == '/**' or name.split('/')[-1] == SECTION):
                continue
            parameters = section.get('ros__parameters') if isinstance(section, dict) else None
            if isinstance(parameters, dict):
                values.update({k: v for k, v in parameters.items()
                               if k == 'respawn' or k.startswith('respawn_')})
    fields = {'respawn': 'enabled'}
    fields.update({f'respawn_{f.name}': f.name for f in dataclasses.fields(RespawnSettings)
                   if f.name != 'enabled'})
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f'{path}: unknown supervisor parameter {unknown[0]} '
                         f'(known: {", ".join(fields)})')
    return RespawnSettings(**{fields[k]: v for k, v in values.items()})


class Backoff:
    """Restart delays of one node: ``initial * 2**(n - 1)`` for its n-th quick death, capped.

    Parameters
    ----------
    settings : RespawnSettings
    """

    def __init__(self, settings: RespawnSettings) -> None:
        self.settings = settings
        self.restarts = 0  # restarts done, ever
        self._failures = 0  # consecutive deaths within stable_period of their start
        self._started_at: float | None = None

    def started(self, now: float) -> None:
        """The node was (re)started at wall-clock time ``now`` (s)."""
        if self._started_at is not None:
            self.restarts += 1
        self._started_at = now

    def died(self, now: float) -> float:
        """The node died at ``now``; returns the delay (s) before restarting it."""
        ran = math.inf if self._started_at is None else now - self._started_at
        self._failures = 1 if ran >= self.settings.stable_period else self._failures + 1
        return self.delay()

    def delay(self) -> float:
        """Delay before the next restart after the current run of failures, s."""
        if self._failures == 0:
            return 0.0
        return min(self.settings.initial_delay * 2.0 ** (self._failures - 1),
                   self.settings.max_delay)

    @property
    def consecutive_failures(self) -> int:
        """Deaths in a row, each within ``stable_period`` of its start."""
        return self._failures
