# The virtual rig (rig-virtual.yaml: every key not given here takes its value) on a mesh within
# 2 % of `fine`, for a reader to see how much the mesh moves an experiment's numbers
# (docs/results.md §2.3): `medium`'s section with 1.5 mm layers and chamber polygons of their
# circles' area, 1.05 % from `fine` at 200 kPa against `medium`'s 12.8 % (docs/convergence.md
# §1.1), at about 2.6× `medium`'s plant step (docs/performance.md §9.2). The controller's model
# and its calibration stay `medium`'s.
mesh: medium:dz=1.5,equal_area=1
