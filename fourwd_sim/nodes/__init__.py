"""
rclpy nodes: thin shells that convert messages and keep time; the core does the physics.

A node's numerical work is tiny (3x3 matrices, one car): multi-threaded BLAS
would only spin idle threads on the other core after every call, stealing
it from the other nodes. So nodes use one BLAS thread (set before numpy loads).
"""
import os as _os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    _os.environ.setdefault(_var, '1')
