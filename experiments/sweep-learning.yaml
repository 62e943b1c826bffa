# Learning sweep — the ilc controller's learning rate γ × smoothing σ_Q on Exp 2's C40 circle and
# R20 square with the reduced plant, regression off (the table's learning alone). 2 × 3 × 2 = 12 runs of 320 control steps (20-step lead-in +
# 3 laps of 100 steps), coarse plant and controller-model mesh. Run it with
#     softbot sweep sweep-learning --workers 2
#     softbot report sweeps/learning
# Results and the choice they led to: docs/control.md. Format: docs/sweeps.md.
name: learning              # output folder sweeps/learning/

base:
  experiment: exp2          # the shipped exp2 (paper protocol)
  plant: reduced            # the reduced-model rig with the frozen differences of rig-virtual.yaml
  loop: closed
  laps: 3
  mesh: coarse              # controller model and plant mesh preset
  controller_model: plain   # every element: the model of the results in docs/control.md §3.1 (default: hyper-reduced)

parameters:                 # grid: every combination, the last key fastest
  base.trajectory: [C40, R20]
  controller.kind: [ilc]
  controller.learning.learning_rate: [0.3, 0.6, 1.0]   # γ per lap
  controller.learning.filter_steps: [1.0, 3.0]         # σ_Q, control steps
  controller.learning.regression: [false]              # the table alone (first laps: the PI)

seed: 0                     # base seed: run i's tracker-noise seed is derived from (0, i)
