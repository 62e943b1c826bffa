"""softbot: full and beam-reduced FEM of fiber-reinforced pneumatic soft continuum robots,
QP inverse kinematics with PI closed loop, virtual and real rigs, MCAP logs and reports.

Internal units: mm, N, s, N/mm^2 (MPa), tonne. User-facing: kPa, mm, s.
"""

import os as _os

# Set before any OpenMP or MKL runtime starts (the package's first import); a user's setting wins.
# OpenMP threads (numba's kernels, MKL's PARDISO) sleep instead of spinning when idle: on a
# loaded 2-core machine spinning made a 2-thread reduced step ~3x slower than one thread
# (measured 10 vs 20 steps/s, the medium mesh); with passive waiting 2 threads are no slower.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# MKL's conditional numerical reproducibility: PARDISO factorises the same matrix to the same
# bits at every call (without it two factorisations differ at 1e-9 mm in the solution, which a
# closed loop amplifies); the code path is the machine's own, so it costs no time (measured,
# medium tangent: 0.89 s against 0.90 s; the portable COMPATIBLE path took 1.35-1.96 s).
_os.environ.setdefault("MKL_CBWR", "AUTO")
# OpenBLAS (numpy's and scipy's dense products) on one thread: softbot's dense products are small
# (the reduced models' tangents, the QP), and OpenBLAS's threads spin on them — the deformable-
# section subspace model's control step was 18.5 ms median with two threads, 8.8 ms with one
# (`softbot bench control --reduced-kinematics sections`, idle 2-core machine); the rigid one's
# is the same either way. The large linear algebra (PARDISO, the element kernels) keeps its threads.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"

KPA = 1e-3  # 1 kPa in N/mm^2
