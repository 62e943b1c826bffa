# Residual-PI sweep — the ilc controller's proportional gain K_p × the first-visit regression (with
# and without its step terms) on
# Exp 2's C40 and R20 with the reduced plant, at the learning rate and smoothing sweep-learning
# chose (γ = 0.6, σ_Q = 3, the shipped defaults). 2 × 2 × 2 × 2 = 16 runs of 320 control steps
# (20-step lead-in + 3 laps), coarse plant and controller-model mesh. Run it with
#     softbot sweep experiments/sweep-learning-kp.yaml --workers 2
# Results: docs/control.md. Format: docs/sweeps.md.
name: learning-kp           # output folder sweeps/learning-kp/

base:
  experiment: exp2
  plant: reduced
  loop: closed
  laps: 3
  mesh: coarse
  controller_model: plain   # every element: the model of the results in docs/control.md §3.2 (default: hyper-reduced)

parameters:                 # grid: every combination, the last key fastest
  base.trajectory: [C40, R20]
  controller.kind: [ilc]
  controller.learning.regression: [false, true]
  controller.learning.regression_lead: [false, true]  # its step terms (no effect with the regression off)
  controller.gains.kp:                                # residual PI, per axis
    - [0.25, 0.25, 0.25]
    - [0.5, 0.5, 0.5]

seed: 0
