"""Checks of a calibration (thesis 7.4.1): target residuals (table 7.2) and cloud offset (7.3).

- :func:`target_residuals` recomputes the targets from their scanner-frame shots, the static
  nav pose and the calibration by direct georeferencing (eq. 7.10 = 7.14, static), and lists the
  differences "known - computed" per target in E, N, Up with their 3D norm and RMS.
- :func:`cloud_offset` fits the rigid transform between a static (levelled, target-oriented)
  cloud and the same shots recomputed from GNSS/AHRS and the calibration, matched point by
  point, with eq. 7.1-7.7 (:func:`mobilemap.calib.rigid.fit_rigid_transform`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobilemap import frames
from mobilemap.calib.rigid import RigidFit, fit_rigid_transform
from mobilemap.errors import EstimationError
from mobilemap.records import Calibration

__all__ = ["CloudOffset", "TargetResiduals", "cloud_offset", "scanner2nav", "target_residuals"]

Float = NDArray[np.float64]


def scanner2nav(
    xyz_s: ArrayLike, r_nav_ned: ArrayLike, rpy_nav_rad: ArrayLike, calibration: Calibration
) -> Float:
    """Static direct georeferencing, eq. 7.10: ``r^n = r_nav + R_b^n (R_s^b r^s + a^b)``.

    Parameters
    ----------
    xyz_s : array_like of shape (N, 3), m
        Points in the scanner frame.
    r_nav_ned : array_like of shape (3,), m
        Navigation centre in the local NED frame.
    rpy_nav_rad : array_like of shape (3,), rad
        Attitude of the body frame.
    calibration : Calibration
        Boresight (omega, phi, kappa) and lever arm.

    Returns
    -------
    ndarray of shape (N, 3), m, local NED.
    """
    p = np.asarray(xyz_s, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise EstimationError(f"xyz_s: expected shape (N, 3), got {p.shape}")
    r_sb = frames.boresight2dcm(*calibration.boresight_rad)
    r_bn = frames.rpy2dcm(np.asarray(rpy_nav_rad, dtype=np.float64))
    a_b = np.asarray(calibration.lever_arm_m, dtype=np.float64)
    r_nav = np.asarray(r_nav_ned, dtype=np.float64)
    return np.asarray(r_nav + (p @ r_sb.T + a_b) @ r_bn.T, dtype=np.float64)


@dataclass(frozen=True, kw_only=True)
class TargetResiduals:
    """Table 7.2: "known - computed" per target.

    Attributes
    ----------
    target_id : ndarray of shape (N,)
    computed_ned : ndarray of shape (N, 3), m
    d_enu : ndarray of shape (N, 3), m
        dE, dN, dU = known - computed.
    d_3d : ndarray of shape (N,), m
    rms_enu : ndarray of shape (3,), m
    rms_3d : float, m
    """

    target_id: NDArray[np.int64]
    computed_ned: Float
    d_enu: Float
    d_3d: Float
    rms_enu: Float
    rms_3d: float

    def rows(self) -> list[dict[str, float]]:
        """One dict per target (``id, dE_m, dN_m, dU_m, d3d_m``), then an ``RMS`` row (id -1)."""
        out = [
            {
                "id": float(i),
                "dE_m": float(d[0]),
                "dN_m": float(d[1]),
                "dU_m": float(d[2]),
                "d3d_m": float(n),
            }
            for i, d, n in zip(self.target_id, self.d_enu, self.d_3d, strict=True)
        ]
        out.append(
            {
                "id": -1.0,
                "dE_m": float(self.rms_enu[0]),
                "dN_m": float(self.rms_enu[1]),
                "dU_m": float(self.rms_enu[2]),
                "d3d_m": self.rms_3d,
            }
        )
        return out


def target_residuals(
    shots_s: ArrayLike,
    known_ned: ArrayLike,
    r_nav_ned: ArrayLike,
    rpy_nav_rad: ArrayLike,
    calibration: Calibration,
    *,
    target_id: ArrayLike | None = None,
) -> TargetResiduals:
    """Recompute the targets by eq. 7.10 and compare them with their known coordinates.

    Parameters
    ----------
    shots_s : array_like of shape (N, 3), m
        Targets measured in the scanner frame.
    known_ned : array_like of shape (N, 3), m
        Known target coordinates in the same local NED frame as ``r_nav_ned`` (convert ENU
        coordinates with :func:`mobilemap.calib.boresight.enu2ned`).
    r_nav_ned : array_like of shape (3,), m
    rpy_nav_rad : array_like of shape (3,), rad
    calibration : Calibration
    target_id : array_like of shape (N,), optional
        Target numbers (default 0..N-1).

    Returns
    -------
    TargetResiduals
    """
    known = np.asarray(known_ned, dtype=np.float64)
    computed = scanner2nav(shots_s, r_nav_ned, rpy_nav_rad, calibration)
    if known.shape != computed.shape:
        raise EstimationError(
            f"known_ned: expected shape {computed.shape} like shots_s, got {known.shape}"
        )
    if not np.all(np.isfinite(known)) or not np.all(np.isfinite(computed)):
        raise EstimationError("target residuals: non-finite coordinates")
    n = known.shape[0]
    ids = np.arange(n) if target_id is None else np.asarray(target_id, dtype=np.int64)
    if ids.shape != (n,):
        raise EstimationError(f"target_id: expected shape ({n},), got {ids.shape}")
    d_ned = known - computed
    d_enu = np.column_stack([d_ned[:, 1], d_ned[:, 0], -d_ned[:, 2]])
    d3 = np.linalg.norm(d_ned, axis=1)
    return TargetResiduals(
        target_id=ids,
        computed_ned=computed,
        d_enu=d_enu,
        d_3d=d3,
        rms_enu=np.sqrt(np.mean(d_enu**2, axis=0)),
        rms_3d=float(np.sqrt(np.mean(d3**2))),
    )


@dataclass(frozen=True, kw_only=True)
class CloudOffset:
    """Table 7.3: rigid offset taking the recomputed cloud onto the static one.

    Attributes
    ----------
    translation_m : ndarray of shape (3,), m
        ``t`` of ``static = R computed + t`` (rotation about the frame origin).
    rotation_angles_rad : ndarray of shape (3,), rad
        (omega, phi, kappa) of ``R`` (eq. 7.5 order).
    mean_offset_m : ndarray of shape (3,), m
        Mean of ``static - computed``, the translation at the centroid without rotation.
    rms_before_m, rms_after_m : float
        RMS 3D distance between matched points before and after applying the fit.
    fit : RigidFit
    """

    translation_m: Float
    rotation_angles_rad: Float
    mean_offset_m: Float
    rms_before_m: float
    rms_after_m: float
    fit: RigidFit


def cloud_offset(cloud_static: ArrayLike, cloud_computed: ArrayLike) -> CloudOffset:
    """Rigid offset between a static cloud and the same points recomputed from GNSS/AHRS.

    Parameters
    ----------
    cloud_static : array_like of shape (N, 3), m
        Reference cloud (scanner levelled and oriented on targets), row i matched with row i of
        ``cloud_computed`` (same shot order, as the thesis requires).
    cloud_computed : array_like of shape (N, 3), m
        The same shots georeferenced by eq. 7.10 with the calibration.

    Returns
    -------
    CloudOffset
    """
    a = np.asarray(cloud_static, dtype=np.float64)
    b = np.asarray(cloud_computed, dtype=np.float64)
    fit = fit_rigid_transform(b, a)
    return CloudOffset(
        translation_m=fit.translation,
        rotation_angles_rad=np.array(fit.rotation_angles_rad),
        mean_offset_m=np.mean(a - b, axis=0),
        rms_before_m=float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))),
        rms_after_m=fit.rms,
        fit=fit,
    )
