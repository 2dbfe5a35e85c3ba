"""Calibration of the gimbal models on measured data (gimbal calibrate)."""
