"""End-to-end workflows over the rig: the calibration loop (gimbal loop)."""
