# The identification protocol of `softbot identify` (docs/identification.md §1): pressures
# commanded directly (no QP, no target positions), logged like every run, then fitted. Units: kPa, s.
#
# The run starts at the channel steps' base (at rest when it is 0), steps the channels in turn at
# once, without a ramp — channel k up as channel k - 1 goes down, the last back down to the base —
# (the actuator-dynamics excitation), then visits the static holds, each ramped to at
# `ramp_kpa_per_step` (the experiments' QP rate limit). Every hold of a robot size lasts its
# `hold_steps` control periods; the last `sample_steps` of them are averaged into one static sample
# (applied pressures, tracker positions: the fit compares the model at the sample's mean applied
# pressures, so the regulators need not have settled, the robot must). A robot that settles slower
# than its samples' start (0.3 s) wants a longer hold.
experiment: identify
protocol:
  dt: 0.1                   # control period, s
  ramp_kpa_per_step: 40.0   # largest command change per period between static holds
  one_module:
    hold_steps: 7           # periods per hold
    sample_steps: 4         # the last periods of a hold that make its sample
    step_low_kpa: 0.0       # the channel steps: base, and the high level of the stepped channel
    step_high_kpa: 150.0    # (their holds bend the robot towards each pair's opposite side)
    # pairs 0, 1, 2: bends between two pairs; elongation; bends in six directions on an
    # elongated robot; elongation with one pair higher
    holds_kpa:
      - [80, 80, 0]
      - [0, 80, 80]
      - [80, 0, 80]
      - [60, 60, 60]
      - [180, 60, 60]
      - [180, 180, 60]
      - [60, 180, 60]
      - [60, 180, 180]
      - [60, 60, 180]
      - [180, 60, 180]
      - [120, 120, 120]
      - [220, 120, 120]
      - [120, 220, 120]
      - [120, 120, 220]
      - [200, 200, 200]
  two_modules:
    hold_steps: 7
    sample_steps: 4
    step_low_kpa: 0.0       # the channel steps bend one module at a time, each pair in turn
    step_high_kpa: 120.0
    # pairs 0-2 (module 1), 3-5 (module 2): both modules bent the same way and in different
    # directions (S shapes); elongation; bends on an elongated robot
    holds_kpa:
      - [80, 0, 0, 80, 0, 0]
      - [0, 80, 0, 0, 80, 0]
      - [0, 0, 80, 0, 0, 80]
      - [100, 0, 0, 0, 100, 0]
      - [0, 100, 0, 0, 0, 100]
      - [0, 0, 100, 100, 0, 0]
      - [80, 80, 80, 80, 80, 80]
      - [180, 60, 60, 180, 60, 60]
      - [60, 180, 60, 60, 180, 60]
      - [60, 60, 180, 60, 60, 180]
      - [160, 160, 160, 160, 160, 160]
