"""Calibration of the rig: camera intrinsics, hub circle and counts per lap, joint offsets; the calibration file."""

from hilgait.calibration.file import (
    Calibration,
    CalibrationError,
    CameraCal,
    HubCal,
    JointsCal,
    MarkerCal,
    load_calibration,
    save_calibration,
    update_calibration,
)

__all__ = ["Calibration", "CalibrationError", "CameraCal", "HubCal", "JointsCal", "MarkerCal", "load_calibration", "save_calibration", "update_calibration"]
