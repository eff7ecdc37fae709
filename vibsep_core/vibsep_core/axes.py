"""The one mapping from the paper frame to the REP-103 axes of poses and sensors.

The paper frame has +x pointing down (gravity) and z along the shaft axes; ROS poses
(``vibsep/world``) and the virtual sensors' axes are ``(X, Y, Z) = (y, -z, -x)``, so Z points
up. ``vibsep_ros.interface`` should take :data:`PAPER_TO_ROS` from here rather than keep its
own copy.
"""

from __future__ import annotations

import numpy as np

#: Paper frame -> REP-103 axes, ``(X, Y, Z) = (y, -z, -x)``: a proper rotation (det +1), so
#: ``PAPER_TO_ROS.T`` maps back. Read-only.
PAPER_TO_ROS = np.array([
    [0.0, 1.0, 0.0],
    [0.0, 0.0, -1.0],
    [-1.0, 0.0, 0.0],
])
PAPER_TO_ROS.setflags(write=False)
