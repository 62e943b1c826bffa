young_kpa: 29.422952
material: neohookean
pair_gains:
- 1.03607
- 0.937419
- 0.988427
- 0.962911
- 1.019727
- 0.984667
mounting:
  rotation_deg:
  - 0.782032
  - 0.324788
  offset_mm:
  - -0.211395
  - -0.18215
  - 0.10133
errors_after_mm:
  hold 0: 0.0784
  hold 1: 0.2259
  hold 2: 0.1919
  hold 3: 0.2295
  hold 4: 0.2546
  hold 5: 0.2816
  hold 6: 0.399
  hold 7: 0.1618
  hold 8: 0.4763
  hold 9: 0.2529
  hold 10: 0.5361
  hold 11: 0.6062
  hold 12: 0.6163
  hold 13: 0.5231
  hold 14: 0.3313
  hold 15: 0.7919
  hold 16: 1.1499
  hold 17: 1.019
  hold 18: 0.1255
identification:
  determined:
    young_over_mean_gain_kpa:
      value: 29.774188
      std: 0.16827811
    gain_ratio[0]:
      value: 1.0484377
      std: 0.0055461447
    gain_ratio[1]:
      value: 0.94860904
      std: 0.0053617351
    gain_ratio[2]:
      value: 1.0002263
      std: 0.0054425483
    gain_ratio[3]:
      value: 0.97440574
      std: 0.0063616065
    gain_ratio[4]:
      value: 1.0318998
      std: 0.0062029137
    gain_ratio[5]:
      value: 0.99642145
      std: 0.0063150473
    rotation_deg[x]:
      value: 0.78203231
      std: 0.2412439
    rotation_deg[y]:
      value: 0.32478823
      std: 0.25387976
    offset_mm[x]:
      value: -0.21139496
      std: 0.14388178
    offset_mm[y]:
      value: -0.18214952
      std: 0.1365742
    offset_mm[z]:
      value: 0.10132963
      std: 0.058038925
    young_kpa:
      value: 29.422952
      std: 0.37566414
  correlations:
    names:
    - young_over_mean_gain_kpa
    - gain_ratio[0]
    - gain_ratio[1]
    - gain_ratio[2]
    - gain_ratio[3]
    - gain_ratio[4]
    - gain_ratio[5]
    - rotation_deg[x]
    - rotation_deg[y]
    - offset_mm[x]
    - offset_mm[y]
    - offset_mm[z]
    - young_kpa
    matrix:
    - - 1.0
      - -0.2938
      - -0.2412
      - -0.269
      - 0.2274
      - 0.2352
      - 0.2345
      - -0.0059
      - -0.0019
      - -0.0125
      - 0.0207
      - 0.5777
      - 0.9187
    - - -0.2938
      - 1.0
      - 0.2375
      - 0.2567
      - -0.8248
      - -0.2115
      - -0.2625
      - -0.02
      - 0.0601
      - 0.0742
      - -0.0296
      - -0.3461
      - -0.4357
    - - -0.2412
      - 0.2375
      - 1.0
      - 0.226
      - -0.2462
      - -0.8178
      - -0.2011
      - -0.0577
      - -0.0461
      - -0.0192
      - 0.0544
      - -0.3209
      - -0.3652
    - - -0.269
      - 0.2567
      - 0.226
      - 1.0
      - -0.214
      - -0.244
      - -0.8239
      - 0.0627
      - -0.026
      - -0.0298
      - -0.0697
      - -0.3359
      - -0.4046
    - - 0.2274
      - -0.8248
      - -0.2462
      - -0.214
      - 1.0
      - 0.0536
      - 0.0578
      - 0.0141
      - 0.0687
      - -0.1109
      - 0.0185
      - 0.2797
      - 0.3477
    - - 0.2352
      - -0.2115
      - -0.8178
      - -0.244
      - 0.0536
      - 1.0
      - 0.0541
      - -0.0466
      - -0.0181
      - 0.0372
      - -0.071
      - 0.2969
      - 0.3457
    - - 0.2345
      - -0.2625
      - -0.2011
      - -0.8239
      - 0.0578
      - 0.0541
      - 1.0
      - 0.0441
      - -0.0426
      - 0.0519
      - 0.091
      - 0.2925
      - 0.3516
    - - -0.0059
      - -0.02
      - -0.0577
      - 0.0627
      - 0.0141
      - -0.0466
      - 0.0441
      - 1.0
      - -0.0124
      - 0.0153
      - 0.9235
      - 0.0078
      - -0.0059
    - - -0.0019
      - 0.0601
      - -0.0461
      - -0.026
      - 0.0687
      - -0.0181
      - -0.0426
      - -0.0124
      - 1.0
      - -0.9318
      - -0.0106
      - -0.0025
      - 0.0002
    - - -0.0125
      - 0.0742
      - -0.0192
      - -0.0298
      - -0.1109
      - 0.0372
      - 0.0519
      - 0.0153
      - -0.9318
      - 1.0
      - 0.0123
      - -0.0055
      - -0.0155
    - - 0.0207
      - -0.0296
      - 0.0544
      - -0.0697
      - 0.0185
      - -0.071
      - 0.091
      - 0.9235
      - -0.0106
      - 0.0123
      - 1.0
      - 0.0247
      - 0.0229
    - - 0.5777
      - -0.3461
      - -0.3209
      - -0.3359
      - 0.2797
      - 0.2969
      - 0.2925
      - 0.0078
      - -0.0025
      - -0.0055
      - 0.0247
      - 1.0
      - 0.6636
    - - 0.9187
      - -0.4357
      - -0.3652
      - -0.4046
      - 0.3477
      - 0.3457
      - 0.3516
      - -0.0059
      - 0.0002
      - -0.0155
      - 0.0229
      - 0.6636
      - 1.0
  correlation_young_mean_gain: 0.9592232
  residual_rms_mm: 0.43248687
  residual_max_mm: 1.1499318
  sample_scatter_mm: 0.58879429
  materials:
    linear:
      residual_rms_mm: 1.0910961
      residual_max_mm: 3.1121701
      robust_cost: 15.458941
      young_kpa: 26.607371
      evaluations: 19
    neohookean:
      residual_rms_mm: 0.43248687
      residual_max_mm: 1.1499318
      robust_cost: 3.322629
      young_kpa: 29.422952
      evaluations: 19
  holds:
  - hold: 0
    kind: hold
    kpa:
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    samples: 4
    tip_mm: 0.0784
    middle_mm: 0.1934
  - hold: 1
    kind: step
    kpa:
    - 115.966
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    samples: 4
    tip_mm: 0.2259
    middle_mm: 0.1459
  - hold: 2
    kind: step
    kpa:
    - 3.947
    - 115.966
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    samples: 4
    tip_mm: 0.1919
    middle_mm: 0.189
  - hold: 3
    kind: step
    kpa:
    - 0.037
    - 3.947
    - 115.966
    - 0.0
    - 0.0
    - 0.0
    samples: 4
    tip_mm: 0.2295
    middle_mm: 0.2432
  - hold: 4
    kind: step
    kpa:
    - 0.0
    - 0.037
    - 3.947
    - 115.966
    - 0.0
    - 0.0
    samples: 4
    tip_mm: 0.2546
    middle_mm: 0.2161
  - hold: 5
    kind: step
    kpa:
    - 0.0
    - 0.0
    - 0.037
    - 3.947
    - 115.966
    - 0.0
    samples: 4
    tip_mm: 0.2816
    middle_mm: 0.1613
  - hold: 6
    kind: step
    kpa:
    - 0.0
    - 0.0
    - 0.0
    - 0.037
    - 3.947
    - 115.966
    samples: 4
    tip_mm: 0.399
    middle_mm: 0.1163
  - hold: 7
    kind: step
    kpa:
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.037
    - 3.947
    samples: 4
    tip_mm: 0.1618
    middle_mm: 0.1741
  - hold: 8
    kind: hold
    kpa:
    - 77.99
    - 0.0
    - 0.0
    - 77.99
    - 0.0
    - 0.019
    samples: 4
    tip_mm: 0.4763
    middle_mm: 0.0499
  - hold: 9
    kind: hold
    kpa:
    - 2.002
    - 77.99
    - 0.0
    - 2.002
    - 77.99
    - 0.0
    samples: 4
    tip_mm: 0.2529
    middle_mm: 0.3598
  - hold: 10
    kind: hold
    kpa:
    - 0.01
    - 2.002
    - 77.99
    - 0.01
    - 2.002
    - 77.99
    samples: 4
    tip_mm: 0.5361
    middle_mm: 0.4211
  - hold: 11
    kind: hold
    kpa:
    - 98.057
    - 0.005
    - 1.569
    - 0.0
    - 98.061
    - 1.569
    samples: 4
    tip_mm: 0.6062
    middle_mm: 0.3309
  - hold: 12
    kind: hold
    kpa:
    - 1.962
    - 98.057
    - 0.004
    - 0.0
    - 1.962
    - 98.06
    samples: 4
    tip_mm: 0.6163
    middle_mm: 0.3426
  - hold: 13
    kind: hold
    kpa:
    - 0.005
    - 1.962
    - 98.057
    - 98.056
    - 0.005
    - 1.962
    samples: 4
    tip_mm: 0.5231
    middle_mm: 0.2783
  - hold: 14
    kind: hold
    kpa:
    - 77.99
    - 77.999
    - 80.493
    - 80.493
    - 77.99
    - 77.999
    samples: 4
    tip_mm: 0.3313
    middle_mm: 0.3038
  - hold: 15
    kind: hold
    kpa:
    - 178.052
    - 60.366
    - 60.372
    - 178.058
    - 60.366
    - 60.366
    samples: 4
    tip_mm: 0.7919
    middle_mm: 0.4218
  - hold: 16
    kind: hold
    kpa:
    - 62.333
    - 177.663
    - 59.977
    - 62.333
    - 177.663
    - 59.977
    samples: 4
    tip_mm: 1.1499
    middle_mm: 0.3571
  - hold: 17
    kind: hold
    kpa:
    - 59.981
    - 62.332
    - 177.662
    - 59.981
    - 62.332
    - 177.662
    samples: 4
    tip_mm: 1.019
    middle_mm: 0.4182
  - hold: 18
    kind: hold
    kpa:
    - 158.033
    - 158.039
    - 160.387
    - 158.033
    - 158.039
    - 160.387
    samples: 4
    tip_mm: 0.1255
    middle_mm: 0.6803
  skipped: []
actuators:
  model: first-order lag with dead time, per channel
  tau_s:
  - 0.14997459
  - 0.14998031
  - 0.14999348
  - 0.14997373
  - 0.14997969
  - 0.14998435
  tau_std_s:
  - 2.9447989e-05
  - 2.7607062e-05
  - 3.3937524e-05
  - 3.1207376e-05
  - 2.7605877e-05
  - 3.1594567e-05
  dead_time_s:
  - 1.4730528e-19
  - 6.4066809e-07
  - 4.2569601e-18
  - 7.6033177e-06
  - 1.1752477e-06
  - 7.9529801e-26
  dead_time_std_s:
  - 3.2232381e-05
  - 3.0108164e-05
  - 3.6397018e-05
  - 3.3849476e-05
  - 3.0107219e-05
  - 3.409345e-05
  residual_rms_kpa:
  - 0.014727325
  - 0.014077722
  - 0.014279089
  - 0.014537612
  - 0.014077085
  - 0.014516499
provenance:
  log: logs/paper/identify/identify-virtual-2module.mcap
  sha256: e49c1b70b9926f132333e3ec4b2009a7fdda9be7a72b2baeca818935d1fc65ab
  created: '2026-12-17T21:19:42+00:00'
  command:
  - .venv/bin/softbot
  - identify
  - --plant
  - virtual
  - --modules
  - '2'
  - --out
  - calibration/rig-virtual-2module.yaml
  - --force
  - --log
  - logs/paper/identify/identify-virtual-2module.mcap
  - --json
  softbot: 0.1.0
settings:
  against: logs/paper/identify/identify-virtual-2module.mcap
  modules: 2
  mesh: medium
  nodes: 15567
  tetrahedra: 71352
  frames: 22
  initial_young_kpa: 28.353104
  holds: 19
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
created: '2026-12-17T21:19:42+00:00'
