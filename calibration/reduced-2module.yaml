young_kpa: 28.353104
initial_young_kpa: 100.0
iterations: 7
converged: true
errors_before_mm:
  elongation_all_pairs_100kpa: 9.707988
  one_pair_200kpa: 21.64964
  two_pairs_150kpa: 16.33364
errors_after_mm:
  elongation_all_pairs_100kpa: 0.279013
  one_pair_200kpa: 0.349787
  two_pairs_150kpa: 0.236112
targets_mm:
  elongation_all_pairs_100kpa:
  - 2.09900599592197e-12
  - -1.5947904598684828e-12
  - 118.43937383884649
  one_pair_200kpa:
  - -42.98035413922029
  - -0.007707320342450852
  - 98.81895572970515
  two_pairs_150kpa:
  - -16.388533103753065
  - -28.40393007648261
  - 105.64798517094847
history:
- young_kpa: 100.0
  objective: 414.86986
  gradient: 5.5610697
- young_kpa: 50.0
  objective: 94.897051
  gradient: 6.4806611
  step: 1.0
- young_kpa: 25.0
  objective: 5.0651278
  gradient: -3.1580007
  step: 1.0
- young_kpa: 28.100226
  objective: 0.1527024
  gradient: -0.1967018
  step: 1.0
- young_kpa: 28.350332
  objective: 0.12797765
  gradient: -0.0022212371
  step: 1.0
- young_kpa: 28.353211
  objective: 0.12797439
  gradient: 8.2681943e-05
  step: 1.0
- young_kpa: 28.353104
  objective: 0.12797429
  gradient: 1.2968964e-06
  step: 1.0
- young_kpa: 28.353104
  objective: 0.12797429
  gradient: 1.2958707e-06
  step: 0.0625
settings:
  against: full
  modules: 2
  mesh: medium
  nodes: 15567
  tetrahedra: 71352
  frames: 22
  frame_spacing_mm: 5.0
  full_model:
    young_kpa: 100.0
    material: linear
    fibers_n_per_mm: 100.0
    solves:
      elongation_all_pairs_100kpa:
        iterations: 15
        seconds: 51.411
      one_pair_200kpa:
        iterations: 59
        seconds: 521.339
      two_pairs_150kpa:
        iterations: 49
        seconds: 238.343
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
software:
  softbot: 0.1.0
created: '2026-12-13T20:57:55+00:00'
