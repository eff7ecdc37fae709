"""Names shared by the derivation and the numeric model, without sympy.

:mod:`vibsep_core.derivation` builds the equations from these names and the run-time model
(:mod:`vibsep_core.model`) indexes states with them; keeping them here lets the model load
without importing sympy.
"""

#: Kinematics variants: the paper's small-angle equations (Eqs. 9, 14) and the exact ones.
VARIANTS = ("paper", "exact")
#: Generalised coordinates in state order: frame translations (m), frame angles and the
#: shaft angle (rad).
COORDINATE_NAMES = ("x", "y", "z", "psi", "theta", "phi", "phi_d")
