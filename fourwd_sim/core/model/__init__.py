"""
The car model of chapter 2: tyre, two-track vehicle, the kernels' parameter vector.

Compiled kernels (:mod:`.jit`) in plain Python; :func:`.vehicle.f` is the model contract.
"""
