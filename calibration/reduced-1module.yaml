young_kpa: 29.196261
initial_young_kpa: 100.0
iterations: 6
converged: true
errors_before_mm:
  elongation_all_pairs_100kpa: 4.490175
  one_pair_200kpa: 19.538739
  two_pairs_150kpa: 16.071656
errors_after_mm:
  elongation_all_pairs_100kpa: 0.192034
  one_pair_200kpa: 0.528455
  two_pairs_150kpa: 0.646672
targets_mm:
  elongation_all_pairs_100kpa:
  - 7.461424956838471e-12
  - -9.074534887370409e-12
  - 56.26254394228794
  one_pair_200kpa:
  - -27.75133467141843
  - -0.0004786181761767275
  - 42.58182419771056
  two_pairs_150kpa:
  - -11.627129409493808
  - -20.14513922316491
  - 48.91699149135147
history:
- young_kpa: 100.0
  objective: 330.11106
  gradient: 2.9507684
- young_kpa: 50.0
  objective: 106.25929
  gradient: 6.2603739
  step: 1.0
- young_kpa: 25.0
  objective: 15.160688
  gradient: -8.0518946
  step: 1.0
- young_kpa: 28.65832
  objective: 0.55960583
  gradient: -0.72709268
  step: 1.0
- young_kpa: 29.186939
  objective: 0.36721965
  gradient: -0.012034071
  step: 1.0
- young_kpa: 29.196261
  objective: 0.36715944
  gradient: -5.1912717e-05
  step: 1.0
- young_kpa: 29.196261
  objective: 0.36716347
  gradient: -5.7345401e-06
  step: 0.0009765625
settings:
  against: full
  modules: 1
  mesh: medium
  nodes: 7959
  tetrahedra: 35676
  frames: 11
  frame_spacing_mm: 5.0
  full_model:
    young_kpa: 100.0
    material: linear
    fibers_n_per_mm: 100.0
    solves:
      elongation_all_pairs_100kpa:
        iterations: 10
        seconds: 18.188
      one_pair_200kpa:
        iterations: 61
        seconds: 169.684
      two_pairs_150kpa:
        iterations: 50
        seconds: 338.178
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
software:
  softbot: 0.1.0
created: '2026-12-13T20:20:05+00:00'
