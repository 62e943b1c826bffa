# Residual-PI sweep for Exp 1's holds — the ilc controller's residual gains K_p × K_i (where the
# table already holds a point's correction, the residual PI mostly passes tracker noise into the
# command) on the reduced plant, 3 repetitions of the 20-point table (1,200 control steps, 60
# scored holds per run), coarse plant and controller-model mesh. 3 × 3 = 9 runs. Run it with
#     softbot sweep experiments/sweep-learning-exp1.yaml --workers 2
# Results: docs/control.md. Format: docs/sweeps.md.
name: learning-exp1         # output folder sweeps/learning-exp1/

base:
  experiment: exp1
  plant: reduced
  loop: closed
  laps: 3
  mesh: coarse
  controller_model: plain   # every element: the model of the results in docs/control.md §3.3 (default: hyper-reduced)

parameters:                 # grid: every combination, the last key fastest
  controller.kind: [ilc]
  controller.learning.residual_kp:
    - [0.0, 0.0, 0.0]
    - [0.25, 0.25, 0.25]
    - [0.5, 0.5, 0.5]
  controller.learning.residual_ki:
    - [0.5, 0.5, 0.5]
    - [1.0, 1.0, 1.0]
    - [2.0, 2.0, 2.0]

seed: 0
