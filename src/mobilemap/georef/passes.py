"""The dispatcher of the compiled georeferencing passes: the exact pass of
:mod:`mobilemap.georef.kernel` or the fast polynomial pass of :mod:`mobilemap.georef.fast`
(a module of its own, so that neither pass imports the other).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mobilemap import frames
from mobilemap.georef.fast import fast_kernel
from mobilemap.georef.interpolate import TrajTable
from mobilemap.georef.kernel import (
    _VINV,
    _XN,
    cloud_kernel,
)
from mobilemap.records import Calibration

if TYPE_CHECKING:
    from mobilemap.georef.frame_table import FrameTable

__all__ = ["run"]

Float = NDArray[np.float64]


def run(
    table: TrajTable,
    t_gps_s: Float,
    *,
    cal: Calibration,
    xyz_s_m: Float | None = None,
    range_m: Float | None = None,
    h_angle_rad: Float | None = None,
    v_angle_rad: Float | None = None,
    sd_t_s: Float | None = None,
    scan_err: Float | None = None,
    ftab: FrameTable | None = None,
    want_xyz: bool = True,
    want_cov: bool = False,
    want_share: bool = False,
    nan_as_zero: bool = False,
    exact: bool = False,
) -> tuple[Float, Float, Float]:
    """Georeference M shots (inputs validated by the callers): :func:`fast_kernel` when the
    coordinates are asked from ``xyz_s_m``, else (or ``exact``) :func:`cloud_kernel`.

    ``xyz_s_m`` None: the scanner vector from the angles. ``ftab`` None: ECEF output.

    Returns
    -------
    xyz : (M, 3) (or (1, 3) if not asked), cov6 : (M, 6) (or (1, 6)), shares : (M, 9) or (1, 9).
    """
    n = int(np.asarray(t_gps_s).size)
    t = np.ascontiguousarray(t_gps_s, dtype=np.float64)
    z1 = np.zeros(1)
    angles = want_cov or xyz_s_m is None

    def col(a: Float | None) -> Float:
        return np.ascontiguousarray(a, dtype=np.float64) if a is not None and angles else z1

    xyz = (
        np.ascontiguousarray(xyz_s_m, dtype=np.float64) if xyz_s_m is not None else np.zeros((1, 3))
    )
    project = ftab is not None
    if project and want_cov and not want_xyz:
        want_xyz = True  # the frame polynomials are evaluated by the coordinate step
    out_xyz = np.empty((n, 3) if want_xyz else (1, 3))
    out_cov = np.empty((n, 6) if want_cov else (1, 6))
    out_sh = np.empty((n, 9) if want_share else (1, 9))
    if ftab is not None:
        seg, xb, cenb, outb, cx, cm = ftab.seg, ftab.xb, ftab.cenb, ftab.outb, ftab.cx, ftab.cm
        inv_d = 1.0 / ftab.half_m
    else:  # ECEF: the identity as the frame polynomials (the fast pass has no branch for it)
        seg = np.zeros(1, dtype=np.int64)
        xb, outb = np.zeros((1, 3)), np.zeros((1, 3))
        cenb = np.zeros((1, 3, 3))
        cx, cm = np.zeros((1, 3, 20)), np.zeros((1, 9, 10))
        cx[0, 0, 1] = cx[0, 1, 2] = cx[0, 2, 3] = 1.0
        cm[0, [0, 4, 8], 0] = 1.0
        inv_d = 1.0
    if n == 0:
        return out_xyz, out_cov, out_sh
    sd_l = np.asarray(cal.sd_lever_arm_m, dtype=np.float64)
    rng_a, h_a, v_a = col(range_m), col(h_angle_rad), col(v_angle_rad)
    sd_a = np.ascontiguousarray(sd_t_s, dtype=np.float64) if want_cov else z1
    traj_args: tuple[Any, ...] = (
        table.t, table.pos, table.cpos, table.trig, table.vel, table.dcm, table.phi,
        table.cov_pos, table.cov_rpy,
    )  # fmt: skip
    cal_args: tuple[Any, ...] = (
        np.ascontiguousarray(frames.boresight2dcm(*cal.boresight_rad)),
        np.asarray(cal.lever_arm_m, dtype=np.float64),
        np.asarray(cal.boresight_rad, dtype=np.float64),
        np.asarray(cal.sd_boresight_rad, dtype=np.float64),
        np.diag(sd_l**2),
        np.asarray(scan_err if scan_err is not None else np.zeros(4), dtype=np.float64),
    )
    frame_args: tuple[Any, ...] = (seg, xb, cenb, outb, cx, cm, inv_d, project)
    if xyz_s_m is None or not want_xyz or exact:
        cloud_kernel(  # type: ignore[call-arg]
            t, xyz, rng_a, h_a, v_a, sd_a, *traj_args, *cal_args, *frame_args,
            xyz_s_m is None, want_xyz, want_cov, want_share, nan_as_zero,
            out_xyz, out_cov, out_sh,
        )  # fmt: skip
        return out_xyz, out_cov, out_sh

    done = np.empty(n, dtype=np.uint8)
    rsb, lever, bore, sd_bore, cov_lever, se = cal_args
    ca = np.concatenate(
        [rsb.ravel(), lever, sd_bore, [np.cos(bore[0]), np.sin(bore[0])], np.diag(cov_lever), se]
    )
    # the (M, k) arrays flattened, no copies: the kernel reads and writes them interleaved
    fast_kernel(  # type: ignore[call-arg]
        t, xyz.reshape(-1), rng_a, h_a, v_a, sd_a, *traj_args, rsb, lever, ca, *frame_args,
        want_cov, want_share, nan_as_zero, _VINV, _XN, out_xyz.reshape(-1),
        out_cov.reshape(-1), out_sh.reshape(-1), done,
    )  # fmt: skip
    rest = np.flatnonzero(done == 0)
    if rest.size:  # sharp turns, long steps, unknown velocities: the per-point pass
        sub: list[Any] = [a[rest] if a.shape[0] == n else a for a in (xyz, rng_a, h_a, v_a, sd_a)]
        o_x = np.empty((rest.size, 3))
        o_c = np.empty((rest.size, 6) if want_cov else (1, 6))
        o_s = np.empty((rest.size, 9) if want_share else (1, 9))
        cloud_kernel(  # type: ignore[call-arg]
            t[rest], *sub, *traj_args, *cal_args, *frame_args,
            False, True, want_cov, want_share, nan_as_zero, o_x, o_c, o_s,
        )  # fmt: skip
        out_xyz[rest] = o_x
        if want_cov:
            out_cov[rest] = o_c
        if want_share:
            out_sh[rest] = o_s
    return out_xyz, out_cov, out_sh
