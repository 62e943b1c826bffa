"""Units. Internal: mm, N, s, N/mm² (MPa), tonne. At every user-facing surface: kPa, mm, s."""

KPA = 1e-3  # 1 kPa in N/mm²
