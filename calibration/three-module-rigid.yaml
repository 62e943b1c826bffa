young_kpa: 27.733832
initial_young_kpa: 100.0
iterations: 6
converged: true
errors_before_mm:
  elongation_all_pairs_100kpa: 15.143658
  one_pair_200kpa: 6.785173
  two_pairs_150kpa: 6.543408
errors_after_mm:
  elongation_all_pairs_100kpa: 0.098015
  one_pair_200kpa: 0.307056
  two_pairs_150kpa: 0.278712
targets_mm:
  elongation_all_pairs_100kpa:
  - 4.0618727121907026e-13
  - -5.375372828081885e-12
  - 180.91780750343915
  one_pair_200kpa:
  - -26.960784094123124
  - -0.005139383934697161
  - 162.45583782538404
  two_pairs_150kpa:
  - -10.087431947078505
  - -17.482862583073924
  - 165.80398734397372
history:
- young_kpa: 100.0
  objective: 159.09256
  gradient: 1.7064079
- young_kpa: 50.0
  objective: 52.242537
  gradient: 2.7236003
  step: 1.0
- young_kpa: 25.0
  objective: 3.1096841
  gradient: -2.448137
  step: 1.0
- young_kpa: 27.454997
  objective: 0.11688132
  gradient: -0.18900793
  step: 1.0
- young_kpa: 27.729634
  objective: 0.090822155
  gradient: -0.0027778448
  step: 1.0
- young_kpa: 27.733832
  objective: 0.090785295
  gradient: -1.013993e-05
  step: 1.0
- young_kpa: 27.733832
  objective: 0.090785295
  gradient: -1.0139259e-05
  step: 0.00390625
settings:
  against: full
  modules: 3
  robot: three-module
  robot_sha256: 8b2ccf12d54e9540b1406338da1b2179e811cba5d89d94d29c0a45609c7be322
  actuators: 9
  mesh: medium
  nodes: 23175
  tetrahedra: 107028
  frames: 33
  frame_spacing_mm: 5.0
  full_model:
    young_kpa: 100.0
    material: linear
    fibers_n_per_mm: 100.0
    solves:
      elongation_all_pairs_100kpa:
        iterations: 34
        seconds: 158.121
      one_pair_200kpa:
        iterations: 45
        seconds: 97.433
      two_pairs_150kpa:
        iterations: 45
        seconds: 119.379
  reduced_model:
    material: linear
    gravity: true
  cases_kpa:
    elongation_all_pairs_100kpa:
    - 100.0
    - 100.0
    - 100.0
    - 100.0
    - 100.0
    - 100.0
    - 100.0
    - 100.0
    - 100.0
    one_pair_200kpa:
    - 200.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    two_pairs_150kpa:
    - 150.0
    - 150.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
  tolerance: 1.0e-06
  kinematics: rigid
software:
  softbot: 0.1.0
created: '2026-12-25T00:54:09+00:00'
