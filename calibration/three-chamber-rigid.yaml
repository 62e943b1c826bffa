young_kpa: 28.856035
initial_young_kpa: 100.0
iterations: 5
converged: true
errors_before_mm:
  elongation_all_pairs_100kpa: 4.030807
  one_pair_200kpa: 19.740033
  two_pairs_150kpa: 16.763224
errors_after_mm:
  elongation_all_pairs_100kpa: 0.203731
  one_pair_200kpa: 1.014148
  two_pairs_150kpa: 1.217111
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
  objective: 343.46099
  gradient: 3.012152
- young_kpa: 50.0
  objective: 113.82744
  gradient: 6.4754619
  step: 1.0
- young_kpa: 25.0
  objective: 14.226396
  gradient: -7.5876487
  step: 1.0
- young_kpa: 28.405517
  objective: 1.4210615
  gradient: -0.64555198
  step: 1.0
- young_kpa: 28.856029
  objective: 1.2755571
  gradient: -0.0082805689
  step: 1.0
- young_kpa: 28.856035
  objective: 1.2756806
  gradient: -0.0081771775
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
  frames: 11
  frame_spacing_mm: 5.0
  full_model:
    young_kpa: 100.0
    material: linear
    fibers_n_per_mm: 100.0
    solves:
      elongation_all_pairs_100kpa:
        iterations: 27
        seconds: 8.248
      one_pair_200kpa:
        iterations: 83
        seconds: 39.35
      two_pairs_150kpa:
        iterations: 85
        seconds: 38.438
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
  kinematics: rigid
software:
  softbot: 0.1.0
created: '2026-12-24T22:57:03+00:00'
