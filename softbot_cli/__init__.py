"""softbot: full and beam-reduced FEM of fiber-reinforced pneumatic soft continuum robots,
QP inverse kinematics with PI closed loop, virtual and real rigs, MCAP logs and reports.

Internal units: mm, N, s, N/mm^2 (MPa), tonne. User-facing: kPa, mm, s.
"""

__version__ = "0.1.0"

KPA = 1e-3  # 1 kPa in N/mm^2
