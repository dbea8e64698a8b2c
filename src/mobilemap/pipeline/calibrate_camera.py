"""The camera part of the "calibrate" step (thesis 11.3): ``[raw] photo_targets`` and ``[raw]
camera`` -> the camera boresight and lever arm in ``products/calibration.toml``.

The targets measured in the station's photos (:mod:`mobilemap.io.photo_targets_csv`) go to the
station's NED frame like the scanner's targets, each photo is resected with the interior
orientation of ``camera.toml`` and the body pose of the station (mean antenna position, averaged
AHRS attitude, antenna lever arm) gives the mounting
(:func:`mobilemap.photo.resection.calibrate_camera_station`). The image sd is
``[options.calibration] photo_target_sd_px`` (default 0.5 px).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mobilemap.calib.boresight import angles2rotvec_jacobian
from mobilemap.calib.station import crs2station_ned
from mobilemap.calib.station_result import CalibrationResult
from mobilemap.errors import EstimationError
from mobilemap.io.camera_toml import read_camera_toml
from mobilemap.io.photo_targets_csv import read_photo_targets
from mobilemap.photo.resection import calibrate_camera_station
from mobilemap.pipeline.inputs import ProjectInputs
from mobilemap.records import GnssFixes

__all__ = ["calibrate_camera"]

DEFAULT_PHOTO_TARGET_SD_PX = 0.5


def calibrate_camera(
    inputs: ProjectInputs, result: CalibrationResult, fixes: GnssFixes
) -> CalibrationResult:
    """``result`` with the camera mounting when the project names photo targets and a camera
    file (else unchanged).

    Raises
    ------
    EstimationError
        A photo with fewer than 6 targets, targets on a plane, no convergence (the file named).
    """
    if not (inputs.has("photo_targets") and inputs.has("camera")):
        return result
    cam = read_camera_toml(inputs.path("camera"))
    pt = read_photo_targets(inputs.path("photo_targets"))
    und = fixes.undulation_m
    und_mean = float(np.nanmean(und)) if np.any(np.isfinite(und)) else None
    crs = inputs.setting("crs")
    ned = crs2station_ned(crs.output, crs.height, pt.xyz_crs_m, result.gnss, und_mean)
    photos = [(ned[pt.photo == name], pt.px[pt.photo == name]) for name in pt.photos()]
    cal = result.calibration
    sd_ant = np.asarray(cal.sd_antenna_lever_arm_m or (0.0, 0.0, 0.0))
    sd_px = float(
        inputs.options("calibration").get("photo_target_sd_px", DEFAULT_PHOTO_TARGET_SD_PX)
    )
    try:
        cs = calibrate_camera_station(
            cam,
            photos,
            result.rpy_nav_rad,
            result.cov_rpy_nav,
            result.gnss.cov_ned_m2,
            np.asarray(cal.antenna_lever_arm_m),
            np.diag(sd_ant**2),
            sigma_px=sd_px,
        )
    except EstimationError as exc:
        raise EstimationError(f"{inputs.rel(inputs.path('photo_targets'))}: {exc}") from None
    b, a = cs.result.boresight_rad, cs.result.lever_arm_m
    # calibration.toml's sds are of (omega, phi, kappa), as the scanner's; cov6 is of the
    # boresight's left rotation vector in b
    minv = np.linalg.inv(angles2rotvec_jacobian(float(b[0]), float(b[1])))
    t = np.eye(6)
    t[:3, :3] = minv
    sd = np.sqrt(np.diag(t @ cs.result.cov6 @ t.T))
    cal = dataclasses.replace(
        cal,
        camera_boresight_rad=(float(b[0]), float(b[1]), float(b[2])),
        sd_camera_boresight_rad=(float(sd[0]), float(sd[1]), float(sd[2])),
        camera_lever_arm_m=(float(a[0]), float(a[1]), float(a[2])),
        sd_camera_lever_arm_m=(float(sd[3]), float(sd[4]), float(sd[5])),
    )
    return dataclasses.replace(result, calibration=cal, camera=cs)
