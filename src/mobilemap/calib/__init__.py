"""Calibration of the platform (thesis 7.4): boresight, lever arms and their validation.

Stages take and return arrays and containers; they never open files.
"""

from mobilemap.calib.attitude_average import AttitudeAverage, RejectedRun, average_attitude_runs
from mobilemap.calib.boresight import (
    BoresightResult,
    antenna_lever_arm_from_scan,
    boresight_from_fit,
    boresight_from_station,
    enu2ned,
    ned2enu,
)
from mobilemap.calib.rigid import RigidFit, fit_rigid_transform
from mobilemap.calib.validation import (
    CloudOffset,
    TargetResiduals,
    cloud_offset,
    scanner2nav,
    target_residuals,
)

__all__ = [
    "AttitudeAverage",
    "BoresightResult",
    "CloudOffset",
    "RejectedRun",
    "RigidFit",
    "TargetResiduals",
    "antenna_lever_arm_from_scan",
    "average_attitude_runs",
    "boresight_from_fit",
    "boresight_from_station",
    "cloud_offset",
    "enu2ned",
    "fit_rigid_transform",
    "ned2enu",
    "scanner2nav",
    "target_residuals",
]
