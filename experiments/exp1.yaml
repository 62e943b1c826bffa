# Experiment 1 — point-to-point control, one-module robot (paper §IV-B, docs/design.md §14).
# Units: mm, kPa, s. Each point is held hold_steps control steps; a point's error is the error at
# the last step of its hold. The table is repeated `repetitions` times (--laps overrides it).
experiment: exp1

protocol:
  modules: 1                # robot modules
  dt: 0.1                   # control period, s
  hold_steps: 20            # steps each point is held (2 s)
  repetitions: 10           # passes through the table
  points:                   # [x, y, z] mm, in order; right half at z = 55, left half at z = 60
    - [0, 0, 50]
    - [5, 5, 55]
    - [10, 10, 55]
    - [10, 5, 55]
    - [10, 0, 55]
    - [10, -5, 55]
    - [10, -10, 55]
    - [5, -10, 55]
    - [5, -5, 55]
    - [5, 0, 55]
    - [0, 0, 55]
    - [0, 0, 60]
    - [-5, 5, 60]
    - [-10, 10, 60]
    - [-10, 5, 60]
    - [-10, -10, 60]
    - [-5, -10, 60]
    - [-5, -5, 60]
    - [-5, 0, 60]
    - [0, 0, 60]

controller:
  loop: closed              # closed | open (y_u = y_d); --open-loop/--closed-loop override
  kind: ilc                 # closed loop: ilc (learned per path phase, PI on the residual; the default) | pi (paper eq. 11); --controller overrides
  gains:                    # y_u = y_d + kp·e + ki·∫e dt, e = y_d − y_m, per axis [x, y, z]
    kp: [0.5, 0.5, 0.5]     # proportional gain, dimensionless
    ki: [2.0, 2.0, 2.0]     # integral gain, 1/s
    integral_limit_mm: 15.0 # anti-windup backstop: |ki·∫e dt| <= this, per axis, mm
  learning:                 # kind ilc only (docs/control.md): C ← C + γ·Q[u + e − C] after each lap / hold
    learning_rate: 0.6      # γ per lap, dimensionless (the first lap is copied whole)
    filter_steps: 3.0       # σ of the Gaussian smoothing along the path, control steps (0 = none)
    hold_window: 5          # Exp 1: last steps of a hold averaged into the point's correction
    correction_limit_mm: 20.0 # |learned correction| <= this, per axis, mm
    regression: true        # a fit of the correction on the target, used where the table has no entry yet
    regression_lead: false  # no step terms: a held point does not move (exp2/exp3: the lead a moving target needs)
    residual_kp: [0.0, 0.0, 0.0]  # the residual PI's gains (default: the PI's): on a hold the table holds the
    residual_ki: [1.0, 1.0, 1.0]  # correction, and K_p only passes tracker noise on (sweep-learning-exp1)
  qp:                       # inverse kinematics QP (docs/design.md §11)
    p_min_kpa: 0.0          # lowest pair pressure, kPa
    p_max_kpa: 250.0        # highest pair pressure, kPa (at most 400, the regulator range)
    dp_max_kpa: 40.0        # largest pressure change per control step (0.1 s), kPa
    epsilon: 0.001          # deformation-energy regularisation ε (ε' = ε·‖W_eaᵀW_ea‖/‖W_aa‖)
    epsilon_norm: fro       # norm in ε': fro | 2 | inf (inf = SoftRobots.Inverse's choice)
    unreachable_tol_mm: 0.5 # predicted residual above which a target is logged as unreachable, mm
    damping: 0.0            # step damping ρ: + ½ρ‖W_eaᵀW_ea‖·‖λ'−λ‖² (0 = none; two modules need it, one module does not)
