"""Bridges to other ecosystems; each submodule needs its optional extra.

- :mod:`proxsmc.interop.control` (``pip install proxsmc[control]``): a controller as a
  discrete python-control ``NonlinearIOSystem``, a plant as its sampled (zero-order hold)
  system, and a python-control plant as a proxsmc plant.
- :mod:`proxsmc.interop.gym` (``pip install proxsmc[gym]``): Gymnasium tracking
  environments; importing the module registers ``proxsmc/PMATracking-v0`` and
  ``proxsmc/PendulumTracking-v0``.

The C exporter, which needs nothing but a C compiler, is :mod:`proxsmc.codegen`.
Nothing is imported here, so ``import proxsmc.interop`` never needs an extra.
"""
