"""The report's sections, each built from the products that exist (None when there are none).

Every function takes a :class:`~mobilemap.report.context.ReportContext` and returns a
:class:`~mobilemap.report.html.Section` or None. On a simulated project the errors against the
truth (:func:`mobilemap.pipeline.evaluate_step.evaluate_project`) stand beside each stated
uncertainty.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.report import figures
from mobilemap.report.context import ReportContext
from mobilemap.report.html import Section, esc, fig_html, fmt, kv_table, markdown, png_html, table

__all__ = ["SECTIONS"]


def _embed_pngs(sec: Section, paths: list[Path], caption: Callable[[Path], str]) -> None:
    for p in paths:
        if p.is_file():
            sec.add(png_html(p.read_bytes(), caption(p)))


# --- project and sensors --------------------------------------------------------------------------
def project_section(cx: ReportContext) -> Section | None:
    cfg = cx.cfg
    if cfg is None:
        return None
    sec = Section("project", "Project and sensors")
    rows: list[tuple[str, Any]] = [
        ("name", cfg.name or cx.root.name),
        ("folder", str(cx.root.resolve())),
        ("GPS week", cfg.gps_week),
        ("leap seconds (GPS - UTC)", cfg.leap_seconds),
        ("output CRS", cfg.crs.output),
        ("heights", cfg.crs.height),
        ("calibration source", f"{cfg.calibration.source} {cfg.calibration.path or ''}".strip()),
    ]
    if cfg.simulation is not None:
        sim = cfg.simulation.model_dump(exclude_none=True)
        rows.append(("simulated", ", ".join(f"{k} {v}" for k, v in sim.items())))
    sec.add(kv_table(rows, caption="project.toml"))
    sens = []
    for name, s in cfg.sensors:
        if s is None:
            continue
        d = s.model_dump(exclude_none=True) if hasattr(s, "model_dump") else {}
        model = d.pop("model", "")
        sens.append((name, model, ", ".join(f"{k} {v}" for k, v in d.items() if v != {})))
    if sens:
        sec.add(table(("sensor", "model", "settings"), sens, caption="sensors ([sensors])"))
    inv = cx.inventory
    if inv:
        sec.h3("Logs: inventory")
        sec.add(
            table(
                (
                    "[raw]",
                    "file",
                    "format",
                    "records",
                    "rejected",
                    "span [s]",
                    "rate [Hz]",
                    "gaps",
                    "longest gap [s]",
                    "records by type",
                ),
                inv,
                caption="every log read again by its reader (mobilemap inspect)",
            )
        )
    return sec


# --- calibration ----------------------------------------------------------------------------------
def calibration_section(cx: ReportContext) -> Section | None:
    cal = cx.calibration
    if cal is None:
        return None
    sec = Section("calibration", "Calibration")
    ev = (cx.evaluation or {}).get("calibration") or {}

    def rows(name: str, v: Any, sd: Any, scale: float, unit: str, err_key: str) -> list[Any]:
        out = []
        errs = (ev.get(name) or {}).get(f"error_{err_key}")
        for k, axis in enumerate(("x", "y", "z") if unit == "mm" else ("omega", "phi", "kappa")):
            row: list[Any] = [f"{name} {axis}", float(v[k]) * scale, float(sd[k]) * scale, unit]
            if errs is not None:
                e = float(errs[k])
                row += [e, e / (float(sd[k]) * scale) if sd[k] else None]
            out.append(row)
        return out

    deg = 180.0 / np.pi
    body = rows("boresight", cal.boresight_rad, cal.sd_boresight_rad, deg, "deg", "deg")
    body += rows("lever_arm", cal.lever_arm_m, cal.sd_lever_arm_m, 1e3, "mm", "mm")
    body += rows(
        "antenna_lever_arm", cal.antenna_lever_arm_m, cal.sd_antenna_lever_arm_m, 1e3, "mm", "mm"
    )
    lat = ["scanner latency", cal.scanner_latency_s * 1e3, cal.sd_scanner_latency_s * 1e3, "ms"]
    if ev.get("latency"):
        e = float(ev["latency"]["error_ms"])
        lat += [e, e / (cal.sd_scanner_latency_s * 1e3) if cal.sd_scanner_latency_s else None]
    body.append(lat)
    head = ["parameter", "value", "sd (1 sigma)", "unit"]
    if ev:
        head += ["error vs truth", "error / sd"]
        body = [r + [None] * (len(head) - len(r)) for r in body]
    sec.add(
        table(head, body, caption="products/calibration.toml (boresight eq. 7.5, lever arms in b)")
    )
    md = cx.data.product("calibration-report.md")
    if md is not None:
        sec.h3("Calibration report (tables 7.1-7.3)")
        sec.add(markdown(md.read_text(encoding="utf-8", errors="replace"), demote=3))
    else:
        sec.p(
            "No products/calibration-report.md: the calibration was not computed from a station"
            " set-up in this project (tables 7.1-7.3 come with mobilemap calibrate).",
            "note",
        )
    _embed_pngs(
        sec,
        [cx.products / n for n in ("calibration.png", "static_scan.png", "latency_bench.png")],
        lambda p: f"products/{p.name}",
    )
    return sec


# --- synchronisation ------------------------------------------------------------------------------
def sync_section(cx: ReportContext) -> Section | None:
    shots = cx.shots
    sync = cx.sync_doc
    if shots is None and sync is None:
        return None
    sec = Section("synchronisation", "Synchronisation")
    if sync:
        clk = sync.get("clock", {})
        rows = [
            ("clock fitted on", sync.get("clock_source")),
            ("clock offset (GPS - laptop) [s]", sync.get("clock_offset_s")),
            ("clock drift [ppm]", clk.get("drift_ppm")),
            ("clock fit residual rms [ms]", _ms(sync.get("clock_residual_rms_s"))),
            ("clock fit stamps used / rejected", f"{clk.get('n_used')} / {clk.get('n_rejected')}"),
            ("scanner latency [ms]", _ms(sync.get("latency_s"))),
            ("sd of the latency [ms]", _ms(sync.get("sd_latency_s"))),
            ("shot period [us]", _us(sync.get("shot_period_s"))),
            ("sd of the shot period [us]", _us(sync.get("sd_shot_period_s"))),
            ("turn between columns [shot periods]", sync.get("turn_periods")),
            ("pauses of the scanner", len(sync.get("pauses_gps_s", []))),
        ]
        sec.add(kv_table(rows, caption="products/sync.json: the laptop clock and the shot timing"))
        pauses = sync.get("pauses_gps_s", [])
        if pauses:
            sec.add(
                table(
                    ("pause", "start [GPS s]", "end [GPS s]", "duration [s]"),
                    [(k + 1, float(a), float(b), float(b - a)) for k, (a, b) in enumerate(pauses)],
                    caption="pauses of the scanner (no shot)",
                )
            )
    if shots is not None:
        t, sd = shots.t_gps_s, shots.sd_t_s
        fin = np.isfinite(t)
        rows2: list[tuple[str, Any]] = [
            ("shots in the stream", len(shots)),
            ("shots timed", int(fin.sum())),
            ("shots untimed", int((~fin).sum())),
            ("zero shots (no return)", int(shots.is_zero.sum())),
            ("median sd of a shot time [ms]", _ms(float(np.nanmedian(sd))) if fin.any() else None),
            ("max sd of a shot time [ms]", _ms(float(np.nanmax(sd))) if fin.any() else None),
        ]
        st = (cx.evaluation or {}).get("shot_times")
        if st:
            rows2 += [
                ("shot time error vs truth: rms [ms]", st.get("rms_ms")),
                ("shot time error vs truth: max [ms]", st.get("max_abs_ms")),
                ("error / sd rms (1 for an honest sd)", st.get("normalised_rms")),
            ]
        sec.add(kv_table(rows2, caption="products/shots.npz"))
        pauses = [tuple(p) for p in (sync or {}).get("pauses_gps_s", [])]
        if fin.any():
            sec.add(fig_html(figures.shot_sd(t, sd, pauses), "every shot's time sd; red: pauses"))
    png = cx.sync_plot
    if png is not None:
        sec.add(
            png_html(
                png,
                "synchronisation recomputed from the raw logs: announcement intervals and pauses,"
                " residuals about the runs, the laptop clock fit's residuals (thesis 7.5)",
            )
        )
    ph = (cx.evaluation or {}).get("photo_times")
    if cx.data.product("photos.csv") is not None:
        n = sum(1 for _ in open(cx.products / "photos.csv", encoding="utf-8")) - 1
        line = f"photos timed: {n} (products/photos.csv)"
        if ph and ph.get("rms_ms") is not None:
            line += (
                f"; error vs truth rms {fmt(ph['rms_ms'])} ms,"
                f" error/sd rms {fmt(ph['normalised_rms'])}"
            )
        sec.p(line)
    return sec


def _ms(v: Any) -> Any:
    return None if v is None else float(v) * 1e3


def _us(v: Any) -> Any:
    return None if v is None else float(v) * 1e6


# --- trajectory -----------------------------------------------------------------------------------
def trajectory_section(cx: ReportContext) -> Section | None:
    d = cx.data
    if not d.methods:
        return None
    from mobilemap.report.project_data import quality_at

    sec = Section("trajectory", "Trajectory")
    method = d.main_method or d.methods[0]
    traj = d.trajectory(method)
    if traj is None or len(traj) == 0:
        sec.p(f"trajectory-{method}.npz could not be read", "bad")
        return sec
    outages = d.outages
    info = cx.json_product(f"trajectory-{method}.json") or {}
    rows = [
        ("method of the cloud", method),
        ("epochs", len(traj)),
        ("span [s]", float(traj.t_gps_s[-1] - traj.t_gps_s[0])),
        ("GNSS", info.get("gnss")),
        ("IMU", info.get("imu")),
        (
            "antenna lever arm [m]",
            ", ".join(f"{v:.3f}" for v in info.get("lever_arm_m", [])) or None,
        ),
        ("GNSS outages", len(outages)),
    ]
    sec.add(kv_table(rows, caption=f"products/trajectory-{method}.csv"))
    xyz = d.to_output(traj)
    q = quality_at(traj.t_gps_s, d.gnss)
    if xyz is not None:
        crs = d.cfg.crs.output if d.cfg is not None else ""
        sec.add(
            fig_html(
                figures.plan_quality(xyz[:, :2], q, traj.t_gps_s, outages, crs_label=crs),
                "plan view of the trajectory coloured by the GNSS quality of the nearest fix"
                " (none: no fix within 2.5 periods); purple: GNSS outages",
            )
        )
    if outages:
        sec.add(
            table(
                ("outage", "start [GPS s]", "duration [s]"),
                [(k + 1, a, b - a) for k, (a, b) in enumerate(outages)],
                caption="GNSS outages" + (" (from the simulation)" if d.truth else ""),
            )
        )
    sd_pos = np.sqrt(np.abs(np.diagonal(traj.cov_pos_ned_m2, axis1=1, axis2=2)))
    sd_att = np.sqrt(np.abs(np.diagonal(traj.cov_rpy_rad2, axis1=1, axis2=2)))
    err = None
    truth = d.truth_trajectory
    if truth is not None:
        from mobilemap.errors import ValidationError
        from mobilemap.trajectory.evaluate import errors_vs_truth

        try:
            err = errors_vs_truth(traj, truth)
        except ValidationError as exc:
            d.problems.append(f"trajectory errors: {exc}")
    from mobilemap import frames

    ned = np.column_stack(
        frames.geodetic2ned(
            traj.lat_rad, traj.lon_rad, traj.h_m, traj.lat_rad[0], traj.lon_rad[0], traj.h_m[0]
        )
    )
    sec.add(
        fig_html(
            figures.trajectory_states(
                traj.t_gps_s, ned, traj.rpy_rad, sd_pos, sd_att, outages, method=method
            ),
            "position and attitude against time with the filter's +/- 2 sigma",
        )
    )
    sec.add(
        fig_html(
            figures.trajectory_sigmas(traj.t_gps_s, sd_pos, sd_att, outages, method=method),
            "the filter's one-sigma against time: position, roll and pitch (fig. 10.12), yaw"
            " (fig. 10.13); purple: GNSS outages",
        )
    )
    if err is not None:
        sec.add(
            fig_html(
                figures.trajectory_errors(
                    err.t_gps_s,
                    err.pos_ned_m,
                    err.rpy_rad,
                    traj.t_gps_s,
                    sd_pos,
                    sd_att,
                    outages,
                    method=method,
                ),
                "errors against the truth (black) inside the filter's +/- 2 sigma (blue)",
            )
        )
    # methods compared
    ev = (cx.evaluation or {}).get("trajectories") or {}
    comp = []
    for m in d.methods:
        t = d.trajectory(m)
        if t is None or len(t) == 0:
            continue
        sp = np.sqrt(np.abs(np.diagonal(t.cov_pos_ned_m2, axis1=1, axis2=2)))
        sa = np.degrees(np.sqrt(np.abs(np.diagonal(t.cov_rpy_rad2, axis1=1, axis2=2))))
        row: list[Any] = [
            m,
            len(t),
            float(np.nanmedian(np.hypot(sp[:, 0], sp[:, 1]))),
            float(np.nanmedian(sp[:, 2])),
            float(np.nanmedian(sa[:, 2])),
        ]
        e = (ev.get(m) or {}).get("all")
        if ev:
            row += (
                [None] * 5
                if not e
                else [
                    e["rmse_h_m"],
                    e["rmse_v_m"],
                    e["rmse_yaw_deg"],
                    e["nees_pos"],
                    e["nees_att"],
                ]
            )
        comp.append(row)
    head = [
        "method",
        "epochs",
        "median sigma_h [m]",
        "median sigma_v [m]",
        "median sigma_yaw [deg]",
    ]
    if ev:
        head += [
            "rmse_h vs truth [m]",
            "rmse_v [m]",
            "rmse_yaw [deg]",
            "NEES pos / dof",
            "NEES att / dof",
        ]
    sec.add(
        table(
            head,
            comp,
            caption="methods compared (NEES per degree of freedom: 1 when the"
            " stated covariance is honest)",
        )
    )
    if ev:
        sub = []
        for m, e in ev.items():
            for part in ("inside", "outside"):
                s = e.get(part)
                if s and s.get("n"):
                    sub.append(
                        (
                            m,
                            f"{part} outages",
                            int(s["n"]),
                            s["rmse_h_m"],
                            s["rmse_v_m"],
                            s["rmse_yaw_deg"],
                            s["max_h_m"],
                        )
                    )
        if sub:
            sec.add(
                table(
                    (
                        "method",
                        "epochs",
                        "n",
                        "rmse_h [m]",
                        "rmse_v [m]",
                        "rmse_yaw [deg]",
                        "max_h [m]",
                    ),
                    sub,
                    caption="errors against truth inside and outside the GNSS outages",
                )
            )
    png = cx.comparison_plot
    if png is not None:
        sec.add(
            png_html(
                png,
                "every method against "
                + ("the truth" if truth is not None else "the first")
                + ": track, errors, GNSS quality strip",
            )
        )
    for w in info.get("warnings", []):
        sec.p(f"warning: {w}", "warn")
    return sec


# --- cloud ----------------------------------------------------------------------------------------
def cloud_section(cx: ReportContext) -> Section | None:
    pts = cx.cloud_sample
    if pts is None:
        return None
    sec = Section("cloud", "Cloud")
    c = pts.cols
    n_file = pts.n_file
    shots = cx.shots
    sample_note = (
        ""
        if len(pts) == n_file
        else f" (figures and statistics on a random {fmt(len(pts))} of them)"
    )
    s3d = np.asarray(c.get("sigma_3d", np.full(len(pts), np.nan)), float)
    rows: list[tuple[str, Any]] = [("points in products/cloud.laz (LAZ header)", n_file)]
    if shots is not None:
        rows += [
            ("shots in the stream", len(shots)),
            ("zero shots (no return)", int(shots.is_zero.sum())),
            ("share of zero shots", f"{100 * float(shots.is_zero.mean()):.2f} %"),
        ]
    if "zero_neighbour" in cx.zero_neighbour_counts:
        rows.append(("points next to a zero shot", cx.zero_neighbour_counts["zero_neighbour"]))
    fin = np.isfinite(s3d)
    if fin.any():
        rows += [
            ("sigma_3d median [m]", float(np.median(s3d[fin]))),
            ("sigma_3d 95th percentile [m]", float(np.percentile(s3d[fin], 95))),
            ("sigma_3d max [m]", float(np.max(s3d[fin]))),
        ]
    xy = np.column_stack([c["x"], c["y"]])
    span = xy.max(axis=0) - xy.min(axis=0) if len(pts) else np.zeros(2)
    rows.append(("extent in plan [m]", f"{span[0]:.1f} x {span[1]:.1f}"))
    rows.append(("height range [m]", f"{np.min(c['z']):.2f} to {np.max(c['z']):.2f}"))
    sec.add(kv_table(rows, caption="products/cloud.laz" + sample_note))
    if fin.any():
        sec.add(
            fig_html(
                figures.cloud_map(
                    xy[fin],
                    s3d[fin],
                    label="sigma_3d [m]",
                    log=True,
                    title="sigma_3d of every point in plan (fig. 10.14)",
                ),
                "the points' 3D uncertainty (eq. 9.21) in plan, log colour scale",
            )
        )
    if len(pts):
        sec.add(
            fig_html(
                figures.density_map(xy, scale=n_file / max(len(pts), 1)),
                "points per square metre in plan (1 m cells)",
            )
        )
    sh = cx.shares
    if sh is not None:
        names, rms, s_rms, how = sh
        sec.add(fig_html(figures.shares_bars(names, rms, s_rms), how))
        sec.add(
            table(
                ("source", "rms share [mm]", "share of the variance"),
                [
                    (
                        n,
                        float(r) * 1e3,
                        f"{100 * float(r) ** 2 / max(float(np.sum(np.square(rms))), 1e-30):.1f} %",
                    )
                    for n, r in zip(names, rms, strict=True)
                ],
                caption=how,
            )
        )
    ev = (cx.evaluation or {}).get("cloud")
    if ev:
        sec.h3("Against the truth (simulated project)")
        cols = ("n", "rmse_3d_m", "p50_3d_m", "p95_3d_m", "mean_mahalanobis2", "coverage_95")
        body = [("all", *[ev["all"].get(k) for k in cols])]
        body += [(b, *[v.get(k) for k in cols]) for b, v in (ev.get("bands") or {}).items()]
        sec.add(
            table(
                ("range band", *cols),
                body,
                caption="errors of the cloud's points against"
                " their true shots (joined on shot_id) beside the stated covariance: honest when"
                " mean_mahalanobis2 is near 3 and coverage_95 near 0.95",
            )
        )
        te = cx.true_errors
        if te is not None:
            err, maha2 = te
            sec.add(
                fig_html(
                    figures.error_vs_sigma(err, s3d, maha2),
                    "true 3D error against the stated sigma_3d, and the normalised errors",
                )
            )
    return sec


# --- assessment -----------------------------------------------------------------------------------
def _flatten(d: Any, prefix: str = "", depth: int = 0) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    if isinstance(d, dict):
        for k, v in d.items():
            out += _flatten(v, f"{prefix}.{k}" if prefix else str(k), depth + 1)
    elif isinstance(d, list):
        if all(isinstance(x, int | float | str | bool) or x is None for x in d) and len(d) <= 12:
            out.append((prefix, ", ".join(fmt(x) for x in d)))
        elif d:
            out.append((prefix, f"{len(d)} items"))
    else:
        out.append((prefix, d))
    return out


_DIST_COLS = ("n", "mean_m", "median_m", "rms_m", "p95_m", "max_m", "mean_h_m", "mean_v_m")


def _assessment_reference(sec: Section, name: str, ref: dict[str, Any]) -> None:
    sec.h3(f"against {name}")
    src = ref.get("source") or {}
    if src:
        sec.p(f"{src.get('path', '')} ({src.get('format', '')}, {fmt(src.get('records'))} records)")
    dist = [
        (m, *[v.get(k) for k in _DIST_COLS])
        for m, v in ref.items()
        if isinstance(v, dict) and "rms_m" in v and "n" in v
    ]
    if dist:
        sec.add(table(("method", *_DIST_COLS), dist, caption="distances of the cloud to " + name))
    bands = [
        (m, b, bv.get("n"), bv.get("rms_m"), bv.get("mean_m"))
        for m, v in ref.items()
        if isinstance(v, dict) and isinstance(v.get("bands"), dict)
        for b, bv in v["bands"].items()
        if isinstance(bv, dict) and "rms_m" in bv
    ]
    if bands:
        sec.add(
            "<details><summary>by range band</summary>"
            + table(("method", "band", "n", "rms_m", "mean_m"), bands)
            + "</details>"
        )
    nz = ref.get("normalised")
    if isinstance(nz, dict):
        exp = nz.get("expected") or {}
        sec.add(
            table(
                ("distance / stated sigma", "value", "expected if the covariance is honest"),
                [(k, nz.get(k), exp.get(k)) for k in ("mean_square", "coverage_95", "median_abs")],
                caption=f"normalised distances along the {nz.get('along', 'normal')}",
            )
        )
    rest = {
        k: v for k, v in ref.items() if k not in {m for m, *_ in dist} | {"source", "normalised"}
    }
    for k, v in rest.items():
        rows = _flatten(v)
        if rows:
            sec.add(f"<details><summary>{esc(k)}</summary>" + kv_table(rows) + "</details>")


def assessment_section(cx: ReportContext) -> Section | None:
    doc = cx.json_product("assessment.json")
    if doc is None:
        return None
    sec = Section("assessment", "Assessment against references")
    sec.p("products/assessment.json (mobilemap assess)")
    refs = doc.get("references") if isinstance(doc, dict) else None
    if isinstance(refs, dict):
        for name, ref in refs.items():
            if isinstance(ref, dict):
                _assessment_reference(sec, str(name), ref)
        for n in doc.get("notes", []) or []:
            sec.p(str(n), "note")
    else:
        groups = doc.items() if isinstance(doc, dict) else [("assessment", doc)]
        for name, v in groups:
            rows = _flatten(v)
            if rows:
                sec.add(kv_table(rows, caption=str(name)))
    folder = cx.products / "assessment"
    if folder.is_dir():
        _embed_pngs(
            sec, sorted(folder.glob("*.png"))[:32], lambda p: f"products/assessment/{p.name}"
        )
    return sec


# --- photogrammetry -------------------------------------------------------------------------------
def _read_csv(p: Path) -> tuple[list[str], list[dict[str, str]]]:
    with p.open(newline="", encoding="utf-8", errors="replace") as fh:
        r = csv.DictReader(fh)
        return list(r.fieldnames or []), list(r)


def _num(s: str | None) -> float | None:
    try:
        v = float(s) if s not in (None, "") else None
    except ValueError:
        return None
    return v


def photo_section(cx: ReportContext) -> Section | None:
    eo, rep = cx.data.product("photo-eo.csv"), cx.data.product("photo-report.md")
    if eo is None and rep is None:
        return None
    sec = Section("photogrammetry", "Photogrammetry")
    if eo is not None:
        head, rows = _read_csv(eo)
        want = [
            "file",
            "t_gps_s",
            "x_m",
            "y_m",
            "z_m",
            "omega_deg",
            "phi_deg",
            "kappa_deg",
            "sd_x_m",
            "sd_y_m",
            "sd_z_m",
            "sd_omega_deg",
            "sd_phi_deg",
            "sd_kappa_deg",
            "source",
        ]
        cols = [c for c in want if c in head]
        adjusted = [r for r in rows if _num(r.get("sd_x_m")) is not None]
        sec.p(
            f"products/photo-eo.csv: {len(rows)} photos, {len(adjusted)} with an adjusted"
            " exterior orientation and its sd"
        )
        body = [
            [
                (
                    _num(r.get(k))
                    if k not in ("file", "source") and _num(r.get(k)) is not None
                    else r.get(k, "")
                )
                for k in cols
            ]
            for r in rows[:200]
        ]
        sec.add(table(cols, body, caption="exterior orientation of every photo"))
        truth = cx.truth_photos
        if truth:
            errs = []
            for r in adjusted:
                t = truth.get(r.get("file", ""))
                if t is None:
                    continue
                dp = [(_num(r.get(k)) or 0.0) - t[k] for k in ("x_m", "y_m", "z_m")]
                sd = [_num(r.get(f"sd_{k}")) or np.nan for k in ("x_m", "y_m", "z_m")]
                errs.append((r["file"], *dp, *sd))
            if errs:
                sec.add(
                    table(
                        ("file", "dx [m]", "dy [m]", "dz [m]", "sd_x [m]", "sd_y [m]", "sd_z [m]"),
                        errs,
                        caption="photo positions against truth/photos.csv beside their sd",
                    )
                )
    if rep is not None:
        sec.h3("products/photo-report.md")
        sec.add(markdown(rep.read_text(encoding="utf-8", errors="replace"), demote=3))
    return sec


# --- modelling ------------------------------------------------------------------------------------
def model_section(cx: ReportContext) -> Section | None:
    p = cx.data.product("planes.csv")
    if p is None:
        return None
    sec = Section("modelling", "Modelling: planes and contours")
    head, rows = _read_csv(p)
    cols = [
        c
        for c in (
            "plane_id",
            "nx",
            "ny",
            "nz",
            "d_m",
            "n_points",
            "area_m2",
            "rms_m",
            "sd_angle_deg",
            "sd_d_m",
        )
        if c in head
    ]
    rows.sort(key=lambda r: -(_num(r.get("n_points")) or 0))
    area = sum(_num(r.get("area_m2")) or 0.0 for r in rows)
    npts = sum(_num(r.get("n_points")) or 0.0 for r in rows)
    sec.p(
        f"products/planes.csv: {len(rows)} planes, {fmt(int(npts))} points in them,"
        f" {area:.1f} m² in all"
    )
    sec.add(
        table(
            cols,
            [
                [_num(r.get(k)) if _num(r.get(k)) is not None else r.get(k, "") for k in cols]
                for r in rows[:60]
            ],
            caption="planes by number of points (the first 60)",
        )
    )
    others = [
        n for n in ("planes.geojson", "contours.dxf", "contours.geojson") if cx.data.product(n)
    ]
    if others:
        sec.p("also written: " + ", ".join(f"products/{n}" for n in others))
    return sec


# --- accounting -----------------------------------------------------------------------------------
_STAGE_LINE = re.compile(r"^(\S+Z) (\S+)\s+(ran|cached)\s+([\d.]+) s  (.*)$")


def _last_run(log: str) -> dict[str, tuple[str, str, float, str]]:
    out: dict[str, tuple[str, str, float, str]] = {}
    for ln in log.splitlines():
        m = _STAGE_LINE.match(ln)
        if m:
            out[m.group(2)] = (m.group(1), m.group(3), float(m.group(4)), m.group(5))
    return out


def accounting_section(cx: ReportContext) -> Section | None:
    cache = cx.json_product("cache.json")
    log_p = cx.data.product("run.log")
    if cache is None and log_p is None and not cx.data.problems:
        return None
    sec = Section("accounting", "Accounting of the run")
    if cache is None and log_p is None:
        sec.p("no products/run.log nor products/cache.json: mobilemap run has not run here", "note")
    log = log_p.read_text(encoding="utf-8", errors="replace") if log_p else ""
    last = _last_run(log)
    stages = [
        s
        for s in ("calibration", "sync", "trajectory", "georeference")
        if s in (cache or {}) or s in last
    ]
    rows = []
    for s in stages:
        when, what, el, summ = last.get(s, ("-", "-", float("nan"), ""))
        rows.append((s, what, when, el, summ))
    sec.add(
        table(
            ("stage", "last run", "at (UTC)", "time [s]", "summary"),
            rows,
            caption="the stages of the last mobilemap run (products/run.log)",
        )
    )
    files: dict[str, dict[str, Any]] = {}
    counts: list[tuple[str, str, Any]] = []
    warnings: list[tuple[str, str]] = []
    for s in stages:
        rep = ((cache or {}).get(s) or {}).get("report") or {}
        acc = rep.get("accounting") or {}
        for name, f in (acc.get("files") or {}).items():
            files.setdefault(name, f)
        for k, v in acc.items():
            if k != "files":
                counts.append((s, k.replace("_", " "), v))
        warnings += [(s, w) for w in rep.get("warnings", [])]
        warnings += [(s, f"check failed: {c}") for c in rep.get("failed_checks", [])]
    if files:
        sec.add(
            table(
                (
                    "file (reader)",
                    "records read",
                    "rejected",
                    "rejected by reason",
                    "bytes skipped",
                ),
                [
                    (
                        n,
                        f.get("records"),
                        f.get("rejected"),
                        ", ".join(
                            f"{k} {v}"
                            for k, v in sorted((f.get("rejected_by_reason") or {}).items())
                        )
                        or "-",
                        f.get("bytes_skipped", 0),
                    )
                    for n, f in files.items()
                ],
                caption="records read and rejected per file, as the stages' readers counted them",
            )
        )
    if counts:
        sec.add(table(("stage", "count", "value"), counts, caption="shots and points"))
    all_w = warnings + [("report", w) for w in cx.data.problems]
    sec.h3(f"Warnings ({len(all_w)})")
    if all_w:
        sec.add(table(("stage", "warning"), all_w))
    else:
        sec.p("no warning", "ok")
    if log:
        sec.add(
            f"<details><summary>products/run.log ({len(log.splitlines())} lines)</summary>"
            f"<pre>{esc(log)}</pre></details>"
        )
    return sec


SECTIONS: tuple[Callable[[ReportContext], Section | None], ...] = (
    project_section,
    calibration_section,
    sync_section,
    trajectory_section,
    cloud_section,
    assessment_section,
    photo_section,
    model_section,
    accounting_section,
)
