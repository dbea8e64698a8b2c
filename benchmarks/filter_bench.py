"""Filter speed on the real car drive: mobilemap ekf-rts beside pyins, IMU epochs per second.

The inputs of ``drive_outages.py`` (the drive with the data authors' 11 RTK outages, see
``drive_common``), read once; the timed part excludes file reading. mobilemap: the forward pass
plus the RTS smoother, after a warm-up run that compiles the numba kernels; pyins: its feedback
filter (it has no smoother) after a one-second warm-up run, its inputs (increments, measurement
tables) prepared outside the timing. Both on one core (``NUMBA_NUM_THREADS`` and the BLAS
threads set to 1 before the imports). The rate is the number of IMU samples the filter
integrated over the wall time (mobilemap: the best of ``--repeat`` runs). Also the smoother
alone: its epochs per second on the drive's forward pass.

Prints ``filter_smoother_rate`` (wall), ``filter_smoother_cpu_rate`` (the same on the process's
CPU time, for a machine shared with other jobs), ``forward_rate``, ``rts_rate`` (filter epochs
per second) and ``pyins_rate`` as ``<name> <value> <unit>``.

Run: ``python benchmarks/filter_bench.py [--repeat 3] [--no-pyins]``.
"""

from __future__ import annotations

import os

for _v in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import drive_common as dc  # noqa: E402
from mobilemap.trajectory.ekf import ekf_forward  # noqa: E402
from mobilemap.trajectory.rts import rts_smooth  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realdata", type=Path, default=dc.REALDATA)
    ap.add_argument("--imu-time-offset-s", type=float, default=None, help="default: from the data")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-pyins", action="store_true", help="skip the pyins run")
    a = ap.parse_args()

    drive = dc.load_drive(a.realdata, imu_time_offset_s=a.imu_time_offset_s)
    cfg = dc.mobilemap_config()
    fwd = ekf_forward(drive.gnss, drive.imu, config=cfg)  # warm-up (numba compilation)
    rts_smooth(fwd)
    t_imu = drive.imu.t_gps_s
    n_imu = int(np.count_nonzero((t_imu >= fwd.t_gps_s[0]) & (t_imu <= fwd.t_gps_s[-1])))
    best, best_fwd, best_rts, best_cpu = np.inf, np.inf, np.inf, np.inf
    for _ in range(max(a.repeat, 1)):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fwd = ekf_forward(drive.gnss, drive.imu, config=cfg)
        t1 = time.perf_counter()
        rts_smooth(fwd)
        t2 = time.perf_counter()
        best_cpu = min(best_cpu, time.process_time() - c0)
        best = min(best, t2 - t0)
        best_fwd = min(best_fwd, t1 - t0)
        best_rts = min(best_rts, t2 - t1)
    print(
        f"mobilemap: {n_imu} IMU epochs, {fwd.t_gps_s.size} filter epochs, {best:.3f} s wall, "
        f"{best_cpu:.3f} s CPU, load average {os.getloadavg()[0]:.1f}"
    )
    dc.print_line("filter_smoother_rate", n_imu / best, "epochs/s")
    # the same on the process's CPU time: on a machine shared with other jobs the wall time
    # counts their time slices too (one thread: CPU time <= wall time)
    dc.print_line("filter_smoother_cpu_rate", n_imu / best_cpu, "epochs/s")
    dc.print_line("forward_rate", n_imu / best_fwd, "epochs/s")
    dc.print_line("rts_rate", fwd.t_gps_s.size / best_rts, "epochs/s")
    if a.no_pyins:
        return
    inp = dc.prepare_pyins(drive, cfg)
    # warm-up on the first second (pyins' numba kernels are compiled at their first call, not
    # cached), then one timed run: it takes minutes
    dc.run_pyins_filter(dataclasses.replace(inp, increments=inp.increments.iloc[:100]))
    t0 = time.perf_counter()
    dc.run_pyins_filter(inp)
    wall = time.perf_counter() - t0
    print(f"pyins: {inp.n_imu} IMU epochs, {wall:.1f} s")
    dc.print_line("pyins_rate", inp.n_imu / wall, "epochs/s")


if __name__ == "__main__":
    main()
