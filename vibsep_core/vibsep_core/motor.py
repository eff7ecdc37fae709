"""Motor torque-speed laws: the DC line of paper Eq. 23 with a variable no-load speed, and
the Kloss curve of an induction motor (:func:`motor_law`).

Eq. 23, ``T = T_s - (T_s / omega) * phi_d_dot``, is the straight characteristic of a DC motor
with stall torque ``T_s`` and no-load speed ``omega``. A drive that changes the armature
voltage shifts that line parallel to itself: the slope ``T_s / omega`` (set by the armature
resistance and motor constant) stays and the no-load speed becomes the drive's setpoint.
At ``setpoint == omega`` the law is Eq. 23 exactly; a setpoint of 0 brakes the shafts.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from . import lazy_numba as numba  # numba.njit, with numba imported at the first kernel call

#: One speed, rad/s, or an array of them (the law is applied elementwise).
Speed = TypeVar("Speed", float, NDArray[np.float64])


@numba.njit(cache=True)
def motor_torque(speed: Speed, setpoint: Speed | float, stall_torque: float, rated_no_load_speed: float) -> Speed:
    """Motor torque on ``phi_d``.

    Parameters
    ----------
    speed : float or ndarray
        Shaft speed ``phi_d_dot`` in rad/s.
    setpoint : float or ndarray
        No-load speed the drive applies, rad/s.
    stall_torque : float
        ``T_s`` in N m, the stall torque at the rated no-load speed.
    rated_no_load_speed : float
        ``omega`` in rad/s (> 0).

    Returns
    -------
    float or ndarray
        ``T_s / omega * (setpoint - speed)`` in N m.
    """
    return stall_torque / rated_no_load_speed * (setpoint - speed)


#: Codes of :data:`vibsep_core.names.MOTOR_MODELS` for the compiled kernels.
LINEAR, INDUCTION = 0, 1


@numba.njit(cache=True)
def motor_law(code: int, speed: float, setpoint: float, stall_torque: float, rated_no_load_speed: float,
              breakdown_torque: float, breakdown_slip: float) -> float:
    """Torque (N m) of one motor on its shaft coordinate, by torque-speed law ``code``.

    ``LINEAR``: :func:`motor_torque`, Eq. 23 shifted to the drive's no-load speed ``setpoint``.

    ``INDUCTION``: the Kloss curve ``T = 2 T_k / (s / s_k + s_k / s)`` with slip
    ``s = 1 - speed / omega`` at the rated synchronous speed ``omega``
    (``rated_no_load_speed``), written as ``2 T_k s s_k / (s^2 + s_k^2)`` (no division by a
    zero slip). A drive that sets the supply frequency (a frequency inverter at constant V/f)
    moves the synchronous speed to ``setpoint`` and keeps the breakdown torque and the
    breakdown *slip speed* ``s_k omega``: ``T = 2 T_k w w_k / (w^2 + w_k^2)`` with
    ``w = setpoint - speed`` and ``w_k = s_k omega``, which is the Kloss curve at
    ``setpoint = omega``. The slip is signed: a shaft faster than synchronous speed brakes
    (generator), as does a setpoint of 0.
    """
    if code == INDUCTION:
        slip_speed = setpoint - speed
        breakdown_slip_speed = breakdown_slip * rated_no_load_speed
        return 2.0 * breakdown_torque * slip_speed * breakdown_slip_speed / (
            slip_speed * slip_speed + breakdown_slip_speed * breakdown_slip_speed)
    return stall_torque / rated_no_load_speed * (setpoint - speed)
