# The virtual rig (docs/design.md §13): the full FEM robot with deliberate, FROZEN differences from the
# controller's model (reduced, linear, calibrated E, nominal geometry). Keep these numbers: they make
# results comparable run to run and with the paper. Units: kPa, mm, s, degrees.
# The `reduced` plant uses the same differences on the reduced model (E from calibration).
material: neohookean            # plant material (the controller assumes corotational linear)
young_kpa: null                 # null: 100 kPa for the virtual (full FEM) rig, calibrated E for `reduced`
poisson: 0.45
fiber_stiffness_n_per_mm: 100.0 # fiber springs per segment (full FEM only)
gravity: true                   # the robot hangs: gravity along +z
pair_efficiency: [1.05, 0.95, 1.00]          # force per kPa, module 1 pairs 0, 1, 2
pair_efficiency_module2: [0.97, 1.03, 1.00]  # module 2 pairs 3, 4, 5
tilt_deg: 1.0                   # mounting tilt of the base ...
tilt_axis: [1.0, 0.0, 0.0]      # ... about +x
regulator_tau_s: 0.15           # first-order lag of the pressure regulators, s
regulator_max_kpa: 400.0        # regulator range 0 … 400 kPa
regulator_bits: 12              # command resolution
tracker_noise_mm: 0.25          # Gaussian noise per axis, seeded by --seed
mesh: medium                    # mesh preset of the plant's FEM (the experiments' mesh)
