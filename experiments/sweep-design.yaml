# Design sweep: the radius of the circle through three-chamber's chambers (docs/robots.md), three
# values, each its own robot. Every point's description is written to sweeps/design/robots/
# (named three-chamber-<hash of its content>), calibrated against its full FEM on the sweep's mesh
# (sweeps/design/calibration/, made by the point's first run) and driven one closed-loop lap of
# C30; `reach: true` also maps its controller model's reach (as `softbot workspace`) at the
# path's height. 3 runs on the coarse mesh: a few minutes with two workers. Run it with
#     softbot sweep sweep-design --dry-run   # every point's design checked, nothing run
#     softbot sweep sweep-design             # local process pool (or --backend ray)
#     softbot report sweeps/design
# Format: docs/sweeps.md §2 (robot keys: docs/robots.md §1).
name: design

base:
  experiment: exp2
  robot: three-chamber        # the design whose keys robot.* vary
  plant: reduced              # each point's reduced-model rig (its own calibration's E)
  loop: closed
  trajectory: C30             # circle Ø30 mm at z = 55
  laps: 1
  mesh: coarse                # each point's mesh, calibration and controller model
  controller_model: plain     # every element (a hyper-reduced model would train once per design)
  reach: true                 # also: tip height range on the axis, reach at z = 55 (index reach.*)

parameters:
  robot.modules[0].chambers.circle_radius_mm: [3.7, 4.0, 4.3]   # mm, three-chamber's: 4.0

seed: 0
