# Experiment 2 — trajectory tracking, one-module robot (paper §IV-B, docs/design.md §14).
# Units: mm, kPa, s. Each trajectory: a lead-in of lead_in_steps steps, linear from home to the
# trajectory's start (logged, not scored), then `laps` laps (--laps overrides) at constant speed.
# Circles start at +x, squares at the corner (+size/2, −size/2); both counter-clockwise about +z,
# centred on the robot axis. Other paths (figure8, lissajous, helix, spiral, waypoints from a CSV
# file; centre, start_deg, tilt_deg): docs/trajectories.md and exp2-paths.yaml.
experiment: exp2

protocol:
  modules: 1                # robot modules
  dt: 0.1                   # control period, s
  home: [0, 0, 50]          # rest tip of one module, mm
  lead_in_steps: 20         # steps from home to the start point
  laps: 10                  # laps of each trajectory
  trajectories:
    - {name: C30, shape: circle, size: 30, z: 55, steps_per_lap: 100}   # size = diameter, mm
    - {name: C40, shape: circle, size: 40, z: 55, steps_per_lap: 100}
    - {name: R20, shape: square, size: 20, z: 55, steps_per_lap: 100}   # size = side, mm
    - {name: R30, shape: square, size: 30, z: 55, steps_per_lap: 100}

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
    regression_lead: true   # ... and on the target's step: the lead a moving target needs behind the regulators' lag
  qp:                       # inverse kinematics QP (docs/design.md §11)
    p_min_kpa: 0.0          # lowest pair pressure, kPa
    p_max_kpa: 250.0        # highest pair pressure, kPa (at most 400, the regulator range)
    dp_max_kpa: 40.0        # largest pressure change per control step (0.1 s), kPa
    epsilon: 0.001          # deformation-energy regularisation ε (ε' = ε·‖W_eaᵀW_ea‖/‖W_aa‖)
    epsilon_norm: fro       # norm in ε': fro | 2 | inf (inf = SoftRobots.Inverse's choice)
    unreachable_tol_mm: 0.5 # predicted residual above which a target is logged as unreachable, mm
    damping: 0.0            # step damping ρ: + ½ρ‖W_eaᵀW_ea‖·‖λ'−λ‖² (0 = none; two modules need it, one module does not)
