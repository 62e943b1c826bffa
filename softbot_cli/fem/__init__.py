"""Force fields of the FEM, as pure array kernels over all elements at once.

Sign convention (every field): a field contributes g(x), the gradient-like generalised force, and its
tangent K = ∂g/∂x; static equilibrium is Σ g(x) = 0 on the free dofs. Elastic fields give the
internal force, loads (pressure, gravity) give minus the external force.
"""

import os as _os

# OpenMP threads (numba's kernels, MKL's PARDISO) sleep instead of spinning when idle: on a
# loaded 2-core machine spinning made a 2-thread reduced step ~3x slower than one thread
# (measured 10 vs 20 steps/s, the medium mesh); with passive waiting 2 threads are no slower.
# Set before any OpenMP runtime starts; an explicit user setting wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
