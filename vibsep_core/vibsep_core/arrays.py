"""The array types of the core's annotations (shapes and units are in each docstring)."""

import numpy as np
from numpy.typing import NDArray

#: float64 arrays: states, coordinates, parameter vectors, readings, spectra.
FloatArray = NDArray[np.float64]
