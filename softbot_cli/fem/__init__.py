"""Force fields of the FEM, as pure array kernels over all elements at once.

Sign convention (every field): a field contributes g(x), the gradient-like generalised force, and its
tangent K = ∂g/∂x; static equilibrium is Σ g(x) = 0 on the free dofs. Elastic fields give the
internal force, loads (pressure, gravity) give minus the external force.
"""
