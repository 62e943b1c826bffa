young_kpa: 98.38542
initial_young_kpa: 100.0
iterations: 3
converged: true
errors_before_mm:
  elongation_all_pairs_100kpa: 0.025313
  one_pair_200kpa: 0.457072
  two_pairs_150kpa: 0.362104
errors_after_mm:
  elongation_all_pairs_100kpa: 0.066739
  one_pair_200kpa: 0.051285
  two_pairs_150kpa: 0.118524
targets_mm:
  elongation_all_pairs_100kpa:
  - 0.0018809297260087723
  - 0.00977045121086964
  - 55.58262494828565
  one_pair_200kpa:
  - -27.80265023604712
  - 0.7799565084613999
  - 41.83029939525424
  two_pairs_150kpa:
  - -12.81022365967557
  - -20.120498194150628
  - 47.63090379999921
history:
- young_kpa: 100.0
  objective: 0.17033736
  gradient: 0.19505457
- young_kpa: 98.36374
  objective: 0.010595865
  gradient: -0.002741436
  step: 1.0
- young_kpa: 98.38542
  objective: 0.010566044
  gradient: -1.3453467e-05
  step: 1.0
- young_kpa: 98.38542
  objective: 0.010566044
  gradient: -1.3453499e-05
  step: 0.0009765625
settings:
  against: full
  modules: 1
  robot: three-chamber
  robot_content_sha256: 3a803c885fc3eb5cc8b999d32b86c642987423a270c6999dd072e048c5838268
  robot_sha256: eb4b277bc1b6f99658202ce92d5bf6e9fa41bd6eaf1d37a2f5fd72162266aa71
  actuators: 3
  mesh: medium
  nodes: 7098
  tetrahedra: 32832
  frames: 21
  frame_spacing_mm: null
  full_model:
    young_kpa: 100.0
    material: linear
    fibers_n_per_mm: 100.0
    solves:
      elongation_all_pairs_100kpa:
        iterations: 27
        seconds: 13.367
      one_pair_200kpa:
        iterations: 83
        seconds: 27.555
      two_pairs_150kpa:
        iterations: 85
        seconds: 23.933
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
created: '2026-12-24T23:01:48+00:00'
