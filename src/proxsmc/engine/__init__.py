"""Pure, compilable laws: each equation of proxsmc written once.

Every function here takes and returns plain floats and float64 arrays, so the
same code runs compiled (numba) in the simulation and batch kernels, is called
from Python by the controller classes, and is the source the C exporter
follows.  Equation numbers refer to Ding, Huang & Cao (the paper in
``shared/seed``).
"""
