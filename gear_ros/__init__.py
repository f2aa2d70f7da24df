"""
gear_ros: active vibration control of a spur gear pair, emulated over ROS 2 (see README.md).

Importing any part of it (the CLI, the nodes, the ROS-free core, the benchmarks) sets one
BLAS thread unless the user set one: the numerics solve many small dense systems (<= a few
hundred unknowns), where OpenBLAS's spinning thread pool is slower (about 6x for a continued
branch on this loaded 2-core machine) and bills a second core while it spins. It only takes
effect where numpy is imported after gear_ros.
"""
import os

for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_name, '1')
