young_kpa: 29.290974
initial_young_kpa: 100.0
iterations: 6
converged: true
errors_before_mm:
  elongation_all_pairs_100kpa: 4.440938
  one_pair_200kpa: 16.377531
  two_pairs_150kpa: 18.12386
errors_after_mm:
  elongation_all_pairs_100kpa: 0.2854
  one_pair_200kpa: 0.570545
  two_pairs_150kpa: 0.663212
targets_mm:
  elongation_all_pairs_100kpa:
  - 0.008941592424734073
  - 0.010373632624428954
  - 56.16171766083973
  one_pair_200kpa:
  - -17.100163230095625
  - -16.295635062997736
  - 44.95041522605205
  two_pairs_150kpa:
  - -0.9654090993939538
  - -25.848799830830576
  - 44.898288032695376
history:
- young_kpa: 100.0
  objective: 308.20987
  gradient: 2.7630373
- young_kpa: 50.0
  objective: 98.793229
  gradient: 5.8497437
  step: 1.0
- young_kpa: 25.0
  objective: 15.020962
  gradient: -7.8011783
  step: 1.0
- young_kpa: 28.740166
  objective: 0.61248261
  gradient: -0.69791505
  step: 1.0
- young_kpa: 29.282911
  objective: 0.42346792
  gradient: -0.0097110561
  step: 1.0
- young_kpa: 29.290974
  objective: 0.42341159
  gradient: -3.9213751e-05
  step: 1.0
- young_kpa: 29.290974
  objective: 0.42341212
  gradient: -1.8628471e-05
  step: 0.0009765625
settings:
  against: full
  modules: 1
  robot: four-chamber
  robot_content_sha256: a32ca8b84298117a518fb15a1fc393c1eaf6d2b9abe1a256860acabe611f5f51
  robot_sha256: 0ec85143013a16f65d3aee95557de43045fdc05167dbb27e0906f8ae8dd544af
  actuators: 4
  mesh: medium
  nodes: 7468
  tetrahedra: 33816
  frames: 11
  frame_spacing_mm: 5.0
  full_model:
    young_kpa: 100.0
    material: linear
    fibers_n_per_mm: 100.0
    solves:
      elongation_all_pairs_100kpa:
        iterations: 39
        seconds: 87.257
      one_pair_200kpa:
        iterations: 87
        seconds: 71.723
      two_pairs_150kpa:
        iterations: 73
        seconds: 33.455
  reduced_model:
    material: linear
    gravity: true
  cases_kpa:
    elongation_all_pairs_100kpa:
    - 100.0
    - 100.0
    - 100.0
    - 100.0
    one_pair_200kpa:
    - 200.0
    - 0.0
    - 0.0
    - 0.0
    two_pairs_150kpa:
    - 150.0
    - 150.0
    - 0.0
    - 0.0
  tolerance: 1.0e-06
  kinematics: rigid
software:
  softbot: 0.1.0
created: '2026-12-25T00:42:39+00:00'
