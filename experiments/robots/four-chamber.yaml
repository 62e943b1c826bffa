# A one-module robot on the paper's body with four single chambers at 45°, 135°, 225° and 315°,
# each its own pressure line (docs/robots.md). Lengths mm, angles degrees about +z from +x.
# Chambers are named m<module>.c<chamber> (both from 0, in the order of angles_deg).
# The four actuation-pipe slots sit between the chambers, at 0°, 90°, 180° and 270°.
name: four-chamber
notes: four chambers of 1.8 mm at 90° on the paper's body, one actuator each

body:                          # the paper's cross-section, four slots
  outer_diameter_mm: 11.5      # D_ro
  lumen_diameter_mm: 4.5       # D_ri: the central lumen (hollow, through the whole body)
  clamp_length_mm: 5.0         # lowest part of module m0 held in the base clamp (fixed)
  slots:                       # actuation-pipe slots, merged with the lumen into one hole
    diameter_mm: 1.5           # D_s
    radius_mm: 2.6             # distance of the slot centres from the axis
    angles_deg: [0, 90, 180, 270]  # slot positions, between the chambers

modules:                       # base to tip
  - length_mm: 55.0            # L
    cap_lengths_mm: [2.0, 2.0] # closed chamber ends: [bottom, top]
    frame_spacing_mm: 5.0      # beam frames of the reduced model (approximate spacing)
    chambers:
      count: 4                 # chambers of this module
      angles_deg: [45, 135, 225, 315]  # chamber centres (m0.c0 … m0.c3)
      circle_radius_mm: 4.0    # circle through the chamber centres
      inner_diameter_mm: 1.8   # the cavity
      outer_diameter_mm: 2.6   # the fiber-reinforced wall
      fibers: true             # fiber rings on the cavity walls

material:                      # the paper's silicone
  law: linear                  # linear (corotational) | neohookean
  young_kpa: 100.0             # E, kPa
  poisson: 0.45                # ν, dimensionless
  density_kg_m3: 1070.0        # ρ, kg/m³

fibers:                        # fiber reinforcement of the chambers that have it
  stiffness_n_per_mm: 100.0    # per spring segment of the mesh, N/mm (0 = no fibers)

actuators:                     # one pressure line per chamber
  - {name: chamber-0, chambers: [m0.c0]}   # 45°: bends the tip towards 225°
  - {name: chamber-1, chambers: [m0.c1]}   # 135°: towards 315°
  - {name: chamber-2, chambers: [m0.c2]}   # 225°: towards 45°
  - {name: chamber-3, chambers: [m0.c3]}   # 315°: towards 135°

passive: []                    # chambers in no actuator (hollow, never pressurised)

trackers:                      # named points on the axis (the centre of the section there)
  - {name: tip, at: tip}       # centre of the top face, z = 50 mm
