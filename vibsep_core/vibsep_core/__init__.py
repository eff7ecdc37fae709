"""Model of a vibrating separator with two geared unbalanced shafts (seven degrees of freedom).

The physics core: parameters, equations of motion derived with sympy, the DC motor law,
integrators and analysis. It never imports ROS.
"""

__version__ = "0.1.0"
