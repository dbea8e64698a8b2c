"""Drift through the data authors' RTK outages on the real car drive: mobilemap and pyins.

On ``../shared/realdata/gnss-imu-drive`` with 11 outages of 15 s, one every 45 s, the first 40 s
after the first GNSS epoch (the GNSS epochs inside them removed): per outage the largest
horizontal distance of the antenna to the removed RTK-fixed positions, then the RMS and the
maximum over the outages, for mobilemap's forward filter (``ekf``), its RTS smoother
(``ekf-rts``) and pyins' feedback filter on the same inputs (see ``drive_common``; pyins 1.0
has no smoother). Prints a per-outage table and the lines ``<name> <value> m``.

Run: ``python benchmarks/drive_outages.py [--imu-time-offset-s -0.13] [--realdata DIR]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import drive_common as dc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realdata", type=Path, default=dc.REALDATA)
    ap.add_argument(
        "--imu-time-offset-s", type=float, default=None, help="default: estimated from the data"
    )
    ap.add_argument(
        "--velocity-lag-s", type=float, default=None, help="default: estimated from the data"
    )
    ap.add_argument("--no-pyins", action="store_true", help="skip the pyins run")
    a = ap.parse_args()

    drive = dc.load_drive(
        a.realdata, imu_time_offset_s=a.imu_time_offset_s, velocity_lag_s=a.velocity_lag_s
    )
    fwd, smo = dc.run_mobilemap(drive)
    scores = {
        "forward": dc.score_drift(dc.forward_solution(fwd), drive),
        "smoother": dc.score_drift(dc.forward_solution(smo), drive),
    }
    if not a.no_pyins:
        inp = dc.prepare_pyins(drive)
        scores["pyins"] = dc.score_drift(dc.pyins_solution(inp, dc.run_pyins_filter(inp)), drive)

    print("largest horizontal distance to the RTK-fixed positions in each outage, m")
    print(f"{'outage':>6} " + " ".join(f"{k:>9}" for k in scores))
    for i in range(len(drive.windows_ms)):
        cells = [s.per_window_m[i] for s in scores.values()]
        print(
            f"{i + 1:>6} " + " ".join(f"{c:9.3f}" if c is not None else f"{'-':>9}" for c in cells)
        )
    print(f"filter updates: {fwd.n_updates}")
    for name, s in scores.items():
        dc.print_line(f"{name}_drift_rms", s.rms_m, "m")
        dc.print_line(f"{name}_drift_max", s.max_m, "m")


if __name__ == "__main__":
    main()
