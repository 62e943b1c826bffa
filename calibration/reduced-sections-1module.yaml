young_kpa: 99.444647
initial_young_kpa: 100.0
iterations: 2
converged: true
errors_before_mm:
  elongation_all_pairs_100kpa: 0.029552
  one_pair_200kpa: 0.070221
  two_pairs_150kpa: 0.21576
errors_after_mm:
  elongation_all_pairs_100kpa: 0.005328
  one_pair_200kpa: 0.081936
  two_pairs_150kpa: 0.101947
targets_mm:
  elongation_all_pairs_100kpa:
  - 3.5877600352473577e-13
  - 1.8059928354949096e-13
  - 56.26254394225269
  one_pair_200kpa:
  - -27.75133578272339
  - -0.00047861989408506017
  - 42.58182309060413
  two_pairs_150kpa:
  - -11.627129440783907
  - -20.145139276972262
  - 48.91699144747011
history:
- young_kpa: 100.0
  objective: 0.02617828
  gradient: 0.063434922
- young_kpa: 99.444644
  objective: 0.0085549878
  gradient: -0.00034098631
  step: 1.0
- young_kpa: 99.444647
  objective: 0.0085675167
  gradient: -0.00031592216
  step: 0.0009765625
settings:
  against: full
  modules: 1
  mesh: medium
  nodes: 7959
  tetrahedra: 35676
  frames: 21
  frame_spacing_mm: null
  full_model:
    young_kpa: 100.0
    material: linear
    fibers_n_per_mm: 100.0
    solves:
      elongation_all_pairs_100kpa:
        iterations: 18
        seconds: 2.277
      one_pair_200kpa:
        iterations: 67
        seconds: 7.316
      two_pairs_150kpa:
        iterations: 76
        seconds: 9.508
  reduced_model:
    material: linear
    gravity: true
  cases_kpa:
    elongation_all_pairs_100kpa:
    - 100.0
    - 100.0
    - 100.0
    one_pair_200kpa:
    - 200.0
    - 0.0
    - 0.0
    two_pairs_150kpa:
    - 150.0
    - 150.0
    - 0.0
  tolerance: 1.0e-06
  kinematics: sections
  basis:
  - affine
  - anticlastic
  - chambers
  - pod3
  - chambers@100
  - chambers@200
software:
  softbot: 0.1.0
created: '2026-12-23T21:24:19+00:00'
