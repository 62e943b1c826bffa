# Gain sweep — closed-loop PI gains K_p × K_i on Exp 2's C40 circle with the reduced plant.
# 3 × 3 = 9 runs of 120 control steps (20-step lead-in + 1 lap of 100 steps), coarse mesh: about
# 1.5 min with two workers. Run it with
#     softbot sweep sweep-gains                             # local process pool, one run per core
#     softbot sweep sweep-gains --backend ray [--address ray://HEAD:10001]
#     softbot report sweeps/gains                           # table + error plots in sweeps/gains/report/
# Re-running the sweep skips the runs already complete. Format: docs/sweeps.md.
name: gains                 # output folder sweeps/gains/ (relative to the working directory)

base:
  experiment: exp2          # the shipped exp2 (paper protocol, default gains kp 0.5, ki 2.0)
  plant: reduced            # the reduced-model rig with the frozen differences of rig-virtual.yaml
  loop: closed
  trajectory: C40           # circle Ø40 mm at z = 55
  laps: 1
  mesh: coarse              # controller model and plant mesh preset
  controller_model: plain   # every element: the model of the results in docs/sweeps.md §5 (default: hyper-reduced)

parameters:                 # grid: every combination, the last key fastest
  controller.kind: [pi]     # the paper's PI (the experiment files' default is ilc)
  controller.gains.kp:      # proportional gain per axis [x, y, z], dimensionless
    - [0.25, 0.25, 0.25]
    - [0.5, 0.5, 0.5]
    - [1.0, 1.0, 1.0]
  controller.gains.ki:      # integral gain per axis, 1/s
    - [1.0, 1.0, 1.0]
    - [2.0, 2.0, 2.0]
    - [4.0, 4.0, 4.0]

seed: 0                     # base seed: run i's tracker-noise seed is derived from (0, i)
