"""Calibration of the rig: camera intrinsics, hub circle and counts per lap, joint offsets."""
