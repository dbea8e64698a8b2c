"""``products/photo-eo.csv``: the exterior orientation of every photo (thesis 11.4-11.6).

Columns of ``truth/photos.csv`` (``file, t_gps_s, x_m, y_m, z_m, omega_deg, phi_deg, kappa_deg,
r11..r33``: projection centre in the output CRS, ellipsoidal height; ``R_c^n`` camera to the local
NED at the projection centre, ``R = Rx(omega) Ry(phi) Rz(kappa)``, elements by rows) plus
``sd_x_m, sd_y_m, sd_z_m, sd_omega_deg, sd_phi_deg, sd_kappa_deg`` and ``source`` (``adjusted``
or ``direct``). A photo may have two rows, one per source.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobilemap import frames
from mobilemap.records import PhotoOrientations

__all__ = ["PHOTO_EO_COLUMNS", "format_photo_eo_csv", "write_photo_eo_csv"]

PHOTO_EO_COLUMNS = (
    ("file", "t_gps_s", "x_m", "y_m", "z_m", "omega_deg", "phi_deg", "kappa_deg")
    + tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
    + ("sd_x_m", "sd_y_m", "sd_z_m", "sd_omega_deg", "sd_phi_deg", "sd_kappa_deg", "source")
)


def format_photo_eo_csv(eo: PhotoOrientations) -> str:
    """The CSV text (header line, one row per orientation)."""
    om, ph, ka = (np.rad2deg(np.atleast_1d(a)) for a in frames.dcm2boresight(eo.r_c_n))
    rows = [",".join(PHOTO_EO_COLUMNS)]
    for k in range(len(eo)):
        r = eo.r_c_n[k].ravel()
        sd = eo.sd[k]
        rows.append(
            f"{eo.names[k]},{eo.t_gps_s[k]:.6f},"
            + ",".join(f"{v:.4f}" for v in eo.xyz_m[k])
            + f",{om[k]:.8f},{ph[k]:.8f},{ka[k]:.8f},"
            + ",".join(f"{v:.10f}" for v in r)
            + ","
            + ",".join(f"{v:.5f}" for v in sd[:3])
            + ","
            + ",".join(f"{v:.7f}" for v in np.rad2deg(sd[3:]))
            + f",{eo.source[k]}"
        )
    return "\n".join(rows) + "\n"


def write_photo_eo_csv(path: str | Path, eo: PhotoOrientations) -> Path:
    """Write :func:`format_photo_eo_csv` to ``path``."""
    p = Path(path)
    p.write_text(format_photo_eo_csv(eo), encoding="ascii")
    return p
