young_kpa: 99.678981
initial_young_kpa: 100.0
iterations: 3
converged: true
errors_before_mm:
  elongation_all_pairs_100kpa: 0.124853
  one_pair_200kpa: 0.042221
  two_pairs_150kpa: 0.085379
errors_after_mm:
  elongation_all_pairs_100kpa: 0.082471
  one_pair_200kpa: 0.042443
  two_pairs_150kpa: 0.100216
targets_mm:
  elongation_all_pairs_100kpa:
  - -2.958912001139732e-13
  - -3.398560318891294e-13
  - 118.43937383862647
  one_pair_200kpa:
  - -42.98031429157205
  - -0.0077073382422802456
  - 98.81897774458398
  two_pairs_150kpa:
  - -16.388534611314753
  - -28.40393300110795
  - 105.647983805883
history:
- young_kpa: 100.0
  objective: 0.012330246
  gradient: 0.018730619
- young_kpa: 99.679137
  objective: 0.0093252379
  gradient: 3.6644004e-05
  step: 1.0
- young_kpa: 99.678981
  objective: 0.0093230437
  gradient: 1.0630975e-05
  step: 0.25
- young_kpa: 99.678981
  objective: 0.0093230437
  gradient: 1.0630859e-05
  step: 0.0009765625
settings:
  against: full
  modules: 2
  mesh: medium
  nodes: 15567
  tetrahedra: 71352
  frames: 43
  frame_spacing_mm: null
  full_model:
    young_kpa: 100.0
    material: linear
    fibers_n_per_mm: 100.0
    solves:
      elongation_all_pairs_100kpa:
        iterations: 28
        seconds: 8.011
      one_pair_200kpa:
        iterations: 83
        seconds: 27.594
      two_pairs_150kpa:
        iterations: 66
        seconds: 28.023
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
    one_pair_200kpa:
    - 200.0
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
  tolerance: 1.0e-06
  kinematics: sections
  basis:
  - affine
  - anticlastic
  - chambers
  - pod3
software:
  softbot: 0.1.0
created: '2026-12-23T21:27:31+00:00'
