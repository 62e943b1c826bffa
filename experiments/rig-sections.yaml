# The virtual rig's frozen differences (rig-virtual.yaml: every key not given here takes its value)
# on the deformable-section reduced model, for `--plant reduced`: the fast physical stand-in for
# the full-FEM rig (docs/results.md §5.2). The hyper-reduced model is fitted with the rig's
# Neo-Hookean material, efficiencies and tilt on first use and cached.
reduced_kinematics: sections    # the reduced plant's cross-sections: rigid | sections
