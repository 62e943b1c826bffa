young_kpa: 23.389582
material: neohookean
pair_gains:
- 0.80422
- 0.730956
- 0.768505
mounting:
  rotation_deg:
  - 1.136652
  - -0.167951
  offset_mm:
  - 0.048677
  - -0.002315
  - -0.025794
errors_after_mm:
  hold 0: 0.0933
  hold 1: 0.1045
  hold 2: 0.2686
  hold 3: 0.284
  hold 4: 0.1209
  hold 5: 0.4469
  hold 6: 0.4128
  hold 7: 0.3625
  hold 8: 0.1984
  hold 9: 0.2606
  hold 10: 0.2976
  hold 11: 0.3296
  hold 12: 0.2183
  hold 13: 0.2333
  hold 14: 0.2929
  hold 15: 0.246
  hold 16: 0.3634
  hold 17: 0.4767
  hold 18: 0.3737
  hold 19: 0.3827
identification:
  determined:
    young_over_mean_gain_kpa:
      value: 30.459403
      std: 0.19502223
    gain_ratio[0]:
      value: 1.0473058
      std: 0.0017504655
    gain_ratio[1]:
      value: 0.95189752
      std: 0.0017631456
    gain_ratio[2]:
      value: 1.0007966
      std: 0.0017453928
    rotation_deg[x]:
      value: 1.1366522
      std: 0.26341646
    rotation_deg[y]:
      value: -0.16795132
      std: 0.25701612
    offset_mm[x]:
      value: 0.048676771
      std: 0.16393734
    offset_mm[y]:
      value: -0.0023153965
      std: 0.16816168
    offset_mm[z]:
      value: -0.025793839
      std: 0.074153119
    young_kpa:
      value: 23.389582
      std: 1.0150258
  correlations:
    names:
    - young_over_mean_gain_kpa
    - gain_ratio[0]
    - gain_ratio[1]
    - gain_ratio[2]
    - rotation_deg[x]
    - rotation_deg[y]
    - offset_mm[x]
    - offset_mm[y]
    - offset_mm[z]
    - young_kpa
    matrix:
    - - 1.0
      - -0.0531
      - 0.0197
      - 0.0333
      - 0.0009
      - 0.0334
      - -0.047
      - 0.0487
      - 0.7596
      - 0.9672
    - - -0.0531
      - 1.0
      - -0.5065
      - -0.4913
      - 0.0042
      - 0.4351
      - -0.1416
      - 0.0
      - -0.0454
      - -0.0674
    - - 0.0197
      - -0.5065
      - 1.0
      - -0.5022
      - -0.3694
      - -0.2217
      - 0.0704
      - -0.1154
      - 0.0124
      - 0.0352
    - - 0.0333
      - -0.4913
      - -0.5022
      - 1.0
      - 0.3689
      - -0.2124
      - 0.0709
      - 0.1166
      - 0.033
      - 0.0321
    - - 0.0009
      - 0.0042
      - -0.3694
      - 0.3689
      - 1.0
      - 0.0258
      - -0.0234
      - 0.922
      - 0.006
      - 0.0014
    - - 0.0334
      - 0.4351
      - -0.2217
      - -0.2124
      - 0.0258
      - 1.0
      - -0.9208
      - 0.0272
      - -0.0144
      - 0.0399
    - - -0.047
      - -0.1416
      - 0.0704
      - 0.0709
      - -0.0234
      - -0.9208
      - 1.0
      - -0.0268
      - 0.0108
      - -0.0535
    - - 0.0487
      - 0.0
      - -0.1154
      - 0.1166
      - 0.922
      - 0.0272
      - -0.0268
      - 1.0
      - 0.0407
      - 0.0505
    - - 0.7596
      - -0.0454
      - 0.0124
      - 0.033
      - 0.006
      - -0.0144
      - 0.0108
      - 0.0407
      - 1.0
      - 0.8077
    - - 0.9672
      - -0.0674
      - 0.0352
      - 0.0321
      - 0.0014
      - 0.0399
      - -0.0535
      - 0.0505
      - 0.8077
      - 1.0
  correlation_young_mean_gain: 0.99904556
  residual_rms_mm: 0.30715258
  residual_max_mm: 0.47672554
  sample_scatter_mm: 0.45047769
  materials:
    linear:
      residual_rms_mm: 2.3854728
      residual_max_mm: 4.2628074
      robust_cost: 33.415342
      young_kpa: 120.60222
      evaluations: 40
    neohookean:
      residual_rms_mm: 0.30715258
      residual_max_mm: 0.47672554
      robust_cost: 0.92288558
      young_kpa: 23.389582
      evaluations: 22
  holds:
  - hold: 0
    kind: hold
    kpa:
    - 0.0
    - 0.0
    - 0.0
    samples: 4
    tip_mm: 0.0933
  - hold: 1
    kind: step
    kpa:
    - 145.053
    - 0.0
    - 0.0
    samples: 4
    tip_mm: 0.1045
  - hold: 2
    kind: step
    kpa:
    - 4.937
    - 145.053
    - 0.0
    samples: 4
    tip_mm: 0.2686
  - hold: 3
    kind: step
    kpa:
    - 0.046
    - 4.937
    - 145.053
    samples: 4
    tip_mm: 0.284
  - hold: 4
    kind: step
    kpa:
    - 0.0
    - 0.046
    - 4.937
    samples: 4
    tip_mm: 0.1209
  - hold: 5
    kind: hold
    kpa:
    - 77.99
    - 77.99
    - 0.024
    samples: 4
    tip_mm: 0.4469
  - hold: 6
    kind: hold
    kpa:
    - 2.002
    - 79.99
    - 77.99
    samples: 4
    tip_mm: 0.4128
  - hold: 7
    kind: hold
    kpa:
    - 77.999
    - 2.012
    - 79.99
    samples: 4
    tip_mm: 0.3625
  - hold: 8
    kind: hold
    kpa:
    - 60.47
    - 58.478
    - 60.48
    samples: 4
    tip_mm: 0.1984
  - hold: 9
    kind: hold
    kpa:
    - 177.663
    - 59.972
    - 59.977
    samples: 4
    tip_mm: 0.2606
  - hold: 10
    kind: hold
    kpa:
    - 180.019
    - 177.662
    - 59.976
    samples: 4
    tip_mm: 0.2976
  - hold: 11
    kind: hold
    kpa:
    - 62.338
    - 180.019
    - 59.976
    samples: 4
    tip_mm: 0.3296
  - hold: 12
    kind: hold
    kpa:
    - 59.981
    - 180.024
    - 177.662
    samples: 4
    tip_mm: 0.2183
  - hold: 13
    kind: hold
    kpa:
    - 59.976
    - 62.338
    - 180.019
    samples: 4
    tip_mm: 0.2333
  - hold: 14
    kind: hold
    kpa:
    - 177.662
    - 59.981
    - 180.024
    samples: 4
    tip_mm: 0.2929
  - hold: 15
    kind: hold
    kpa:
    - 121.451
    - 118.444
    - 121.462
    samples: 4
    tip_mm: 0.246
  - hold: 16
    kind: hold
    kpa:
    - 218.012
    - 119.947
    - 119.955
    samples: 4
    tip_mm: 0.3634
  - hold: 17
    kind: hold
    kpa:
    - 121.916
    - 218.008
    - 119.951
    samples: 4
    tip_mm: 0.4767
  - hold: 18
    kind: hold
    kpa:
    - 119.956
    - 121.916
    - 218.008
    samples: 4
    tip_mm: 0.3737
  - hold: 19
    kind: hold
    kpa:
    - 198.035
    - 198.045
    - 200.54
    samples: 4
    tip_mm: 0.3827
  skipped: []
actuators:
  model: first-order lag with dead time, per channel
  tau_s:
  - 0.14981331
  - 0.14988724
  - 0.14988808
  tau_std_s:
  - 3.8491339e-05
  - 4.4172622e-05
  - 5.3721897e-05
  dead_time_s:
  - 0.00015753005
  - 0.00010622373
  - 9.318296e-05
  dead_time_std_s:
  - 4.1633779e-05
  - 4.7517349e-05
  - 5.6525034e-05
  residual_rms_kpa:
  - 0.022786201
  - 0.02478152
  - 0.025705266
provenance:
  log: logs/paper/identify/identify-virtual.mcap
  sha256: ad4dbf45af536ec146670823aff59e268d467193baf0c7d7c1b65e60993bd29c
  created: '2026-12-17T20:37:54+00:00'
  command:
  - .venv/bin/softbot
  - identify
  - --plant
  - virtual
  - --out
  - calibration/rig-virtual.yaml
  - --force
  - --log
  - logs/paper/identify/identify-virtual.mcap
  - --json
  softbot: 0.1.0
settings:
  against: logs/paper/identify/identify-virtual.mcap
  modules: 1
  mesh: medium
  nodes: 7959
  tetrahedra: 35676
  frames: 11
  initial_young_kpa: 29.196261
  holds: 20
  fitted:
  - young_kpa
  - pair_gains
  - mounting.rotation_deg
  - mounting.offset_mm
  - material
  - actuators
  solver: scipy.optimize.least_squares (trf, soft_l1 loss, f_scale 1.0 mm)
  gradients: 'analytic: W_ea for the gains, implicit differentiation for E and gravity,
    central differences for the rotation matrix'
software:
  softbot: 0.1.0
created: '2026-12-17T20:37:54+00:00'
