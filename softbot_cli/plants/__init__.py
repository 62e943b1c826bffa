"""Plants: what produces the measured position (virtual rig, reduced rig, real hardware)."""
