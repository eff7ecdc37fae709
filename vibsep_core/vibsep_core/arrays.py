"""The array types of the core's annotations (shapes and units are in each docstring)."""

from typing import Any

import numpy as np
from numpy.typing import NDArray

#: float64 arrays: states, coordinates, parameter vectors, readings, spectra.
FloatArray = NDArray[np.float64]
#: Complex arrays (complex128 at run time; numpy's stubs type what linear algebra returns as any
#: complexfloating): harmonic amplitudes (``q = Re(X exp(i phi_d))``), dynamic stiffnesses.
ComplexArray = NDArray[np.complexfloating[Any, Any]]
#: bool arrays: masks, observability flags.
BoolArray = NDArray[np.bool_]
