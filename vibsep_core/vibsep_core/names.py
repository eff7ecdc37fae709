"""Names and limits the whole twin shares, importing nothing but the standard library.

The coordinates and kinematics variants, the corners and their default sensors, the keys of the
operating figures and the health limits of a diagnosis. The derivation, the numeric model, the
nodes and the command lines take them from here, so that a caller that only needs a name (a
ROS parameter callback, ``vibsep --help``, the Rerun scene) loads no numpy, scipy, numba or
sympy, and so that each one is written once.
"""

#: Kinematics variants: the paper's small-angle equations (Eqs. 9, 14) and the exact ones.
VARIANTS = ("paper", "exact")
#: Generalised coordinates in state order: frame translations (m), frame angles and the
#: shaft angle (rad).
COORDINATE_NAMES = ("x", "y", "z", "psi", "theta", "phi", "phi_d")

#: Kinds of drive: ``geared`` (the paper's: one motor, the spur gear ties shaft 2 to shaft 1,
#: seven degrees of freedom) and ``self_synchronised`` (no gear: each shaft its own motor and
#: its own angle, eight degrees of freedom; the shafts lock into step through the frame's
#: vibration, or do not).
DRIVES = ("geared", "self_synchronised")
#: Motor torque-speed laws: the paper's straight DC line (Eq. 23) or the Kloss curve of an
#: induction motor.
MOTOR_MODELS = ("linear", "induction")
#: Generalised coordinates of the ``self_synchronised`` drive: the frame's six, then shaft 1's
#: angle ``phi_1`` and shaft 2's ``phi_2`` (shaft 2 turns at ``-phi_2`` about its axis, so that
#: ``phi_1 - phi_2`` is the phase difference the gear holds at ``gear_phase_error``).
SYNC_COORDINATE_NAMES = ("x", "y", "z", "psi", "theta", "phi", "phi_1", "phi_2")

#: Signs ``(y, z)`` of the four leaf-spring points ``(x_1, ±y_1, ±z_1)`` in corner order, the
#: order of ``spring_stiffness_factors`` and of the default sensors: 1 = ``(x_1, +y_1, +z_1)``,
#: 2 = ``(x_1, +y_1, -z_1)``, 3 = ``(x_1, -y_1, +z_1)``, 4 = ``(x_1, -y_1, -z_1)``.
CORNER_SIGNS = ((1, 1), (1, -1), (-1, 1), (-1, -1))
#: The corner signs as a diagnosis' findings print them, in corner order.
CORNER_LABELS = ("+y, +z", "+y, \u2212z", "\u2212y, +z", "\u2212y, \u2212z")
#: The twin's virtual accelerometers, one at each spring point in corner order (``corner_i`` at
#: corner ``i``); a measured machine's sensors use the same names.
DEFAULT_SENSOR_NAMES = ("corner_1", "corner_2", "corner_3", "corner_4")

#: The keys of one sensor's operating figures in ``vibsep monitor --json`` and
#: ``monitor/metrics``: stroke (mm), acceleration (g), working angle (deg), lateral motion (mm)
#: and rectilinearity (1, dimensionless).
FIGURE_KEYS = ("stroke_mm", "acceleration_g", "working_angle_deg", "lateral_mm", "rectilinearity")

#: A diagnosis is a WARN when an observable spring's stiffness factor (stiffness relative to
#: nominal, dimensionless) is below this.
SPRING_WARN = 0.85
#: A diagnosis is an ERROR when an observable spring's stiffness factor (dimensionless) is below
#: this.
SPRING_ERROR = 0.7
#: A diagnosis is a WARN when the two shafts' unbalance factors differ by more than this
#: fraction of their mean (dimensionless, 0.1 = 10 %).
UNBALANCE_WARN = 0.1
