# The paper's one-module robot (Fig. 3; docs/robots.md, docs/design.md §2): six fiber-reinforced
# chambers in three pairs. Lengths mm, angles degrees about +z from +x, pressures kPa.
# Chambers are named m<module>.c<chamber> (both from 0, in the order of angles_deg).
name: paper-1module
notes: the robot of the paper, one module; RobotGeometry(n_modules=1)

body:                          # the cross-section every module shares
  outer_diameter_mm: 11.5      # D_ro
  lumen_diameter_mm: 4.5       # D_ri: the central lumen (hollow, through the whole body)
  clamp_length_mm: 5.0         # lowest part of module m0 held in the base clamp (fixed)
  slots:                       # actuation-pipe slots, merged with the lumen into one hole
    diameter_mm: 1.5           # D_s
    radius_mm: 2.6             # distance of the slot centres from the axis
    angles_deg: [60, 180, 300] # slot positions

modules:                       # base to tip
  - length_mm: 55.0            # L
    cap_lengths_mm: [2.0, 2.0] # closed chamber ends: [bottom, top]
    frame_spacing_mm: 5.0      # beam frames of the reduced model (approximate spacing)
    chambers:
      count: 6                 # chambers of this module
      angles_deg: [30, 90, 150, 210, 270, 330]  # chamber centres (m0.c0 … m0.c5)
      circle_radius_mm: 4.0    # circle through the chamber centres (D_cp / 2)
      inner_diameter_mm: 1.5   # D_ci: the cavity
      outer_diameter_mm: 2.5   # D_co: the fiber-reinforced wall
      fibers: true             # fiber rings on the cavity walls

material:                      # the silicone (Ecoflex 00-50, equivalent modulus of the full FEM)
  law: linear                  # linear (corotational) | neohookean
  young_kpa: 100.0             # E, kPa
  poisson: 0.45                # ν, dimensionless
  density_kg_m3: 1070.0        # ρ, kg/m³

fibers:                        # fiber reinforcement of the chambers that have it
  stiffness_n_per_mm: 100.0    # per spring segment of the mesh, N/mm (0 = no fibers)

actuators:                     # pressure lines: pair k is the chambers at 120°·k ± 30°
  - {name: pair-0, chambers: [m0.c0, m0.c5]}   # 30° and 330°: bends the tip towards 180°
  - {name: pair-1, chambers: [m0.c1, m0.c2]}   # 90° and 150°: towards 300°
  - {name: pair-2, chambers: [m0.c3, m0.c4]}   # 210° and 270°: towards 60°

passive: []                    # chambers in no actuator (hollow, never pressurised)

trackers:                      # named points on the axis (the centre of the section there)
  - {name: tip, at: tip}       # centre of the top face, z = 50 mm
