"""DC motor torque-speed law (paper Eq. 23) with a variable no-load speed.

Eq. 23, ``T = T_s - (T_s / omega) * phi_d_dot``, is the straight characteristic of a DC motor
with stall torque ``T_s`` and no-load speed ``omega``. A drive that changes the armature
voltage shifts that line parallel to itself: the slope ``T_s / omega`` (set by the armature
resistance and motor constant) stays and the no-load speed becomes the drive's setpoint.
At ``setpoint == omega`` the law is Eq. 23 exactly; a setpoint of 0 brakes the shafts.
"""

from __future__ import annotations

from typing import TypeVar

import numba
import numpy as np
from numpy.typing import NDArray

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
