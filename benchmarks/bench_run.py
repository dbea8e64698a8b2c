"""Benchmark: ``mobilemap run --force`` on a 10-minute boulevard survey (target: under 10 s wall
on 2 cores, compiled code cached by a first run).

Usage: ``python benchmarks/bench_run.py [PROJECT]``. Without a project, the survey (boulevard,
seed 21, 600 s) is simulated once into ``$MOBILEMAP_BENCH_CACHE`` (default
``~/.cache/mobilemap-bench``) under a key of the simulator's source, and reused. The project is
run once (numba compiles or loads its cache, products written), then ``mobilemap run --force
--json`` is timed in a fresh process, as a user runs it.

Prints ``<name> <value> <unit>`` lines: ``run_600s_wall`` (the timed run, process start to
exit), ``run_600s_cpu`` (user + system of the run and its children), ``run_600s_peak_rss`` (the
run's process tree, sampled), each stage's time ``stage_<name>``, the parts of the
georeferencing stage ``georef_<part>`` (plan: trajectory table and frame fit; georeference:
the compiled pass; write: LAZ with lazrs' parallel compression), ``startup`` (imports and
project loading: the wall time outside the stages), and ``points``.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

SEED, DURATION_S = 21, 600


def _tree_rss(pid: int) -> int:
    """Summed RSS (bytes) of ``pid`` and its descendants."""
    page = os.sysconf("SC_PAGE_SIZE")
    parents: dict[int, int] = {}
    rss: dict[int, int] = {}
    for e in os.listdir("/proc"):
        if e.isdigit():
            try:
                s = Path(f"/proc/{e}/stat").read_text()
            except OSError:
                continue
            r = s[s.rindex(")") + 2 :].split()
            parents[int(e)], rss[int(e)] = int(r[1]), int(r[21]) * page
    tree, grow = {pid}, True
    while grow:
        grow = False
        for q, pp in parents.items():
            if pp in tree and q not in tree:
                tree.add(q)
                grow = True
    return sum(rss.get(q, 0) for q in tree)


def _survey() -> Path:
    import mobilemap.sim

    src = Path(mobilemap.sim.__file__).parent
    h = hashlib.sha1()
    for p in sorted(src.rglob("*.py")):
        h.update(p.read_bytes())
    cache = Path(os.environ.get("MOBILEMAP_BENCH_CACHE", Path.home() / ".cache/mobilemap-bench"))
    root = cache / f"boulevard{DURATION_S}-s{SEED}-{h.hexdigest()[:10]}"
    if not (root / ".done").exists():
        from mobilemap.sim.project import simulate_project

        simulate_project(root, "boulevard", seed=SEED, duration_s=DURATION_S)
        (root / ".done").touch()
    return root


def _mobilemap() -> list[str]:
    exe = Path(sys.executable).with_name("mobilemap")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "mobilemap"]


def run(project: Path) -> list[tuple[str, float, str]]:
    """Warm-up run, then the timed ``run --force --json``; the figures."""
    subprocess.run([*_mobilemap(), "run", str(project)], check=True, capture_output=True)
    t0 = time.perf_counter()
    p = subprocess.Popen(
        [*_mobilemap(), "run", str(project), "--force", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    peak, chunks = 0, []
    os.set_blocking(p.stdout.fileno(), False)  # type: ignore[union-attr]
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        chunks.append(p.stdout.read() or b"")  # type: ignore[union-attr]
        if pid:
            break
        peak = max(peak, _tree_rss(p.pid))
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    os.set_blocking(p.stdout.fileno(), True)  # type: ignore[union-attr]
    out = b"".join(chunks) + (p.stdout.read() or b"")  # type: ignore[union-attr]
    if p.returncode != 0:
        raise SystemExit(f"mobilemap run --force failed (exit {p.returncode})")
    # the run's own rusage holds its children once they are waited for (the trajectory's)
    cpu = ru.ru_utime + ru.ru_stime
    rss = ru.ru_maxrss * 1024
    doc = json.loads(out)
    figs = [("run_600s_wall", wall, "s"), ("run_600s_cpu", cpu, "s")]
    figs.append(("run_600s_peak_rss", max(peak, rss) / 1e9, "GB"))
    stages = doc.get("stages", [])
    for st in stages:
        figs.append((f"stage_{st['stage']}", float(st["elapsed_s"]), "s"))
    for st in stages:
        for part, sec in st.get("parts_s", {}).items():
            if part != "total":
                figs.append((f"georef_{part}", float(sec), "s"))
    figs.append(("startup", wall - sum(float(s["elapsed_s"]) for s in stages), "s"))
    import laspy

    n = laspy.open(project / "products" / "cloud.laz").header.point_count
    figs.append(("points", float(n), "pts"))
    return figs


if __name__ == "__main__":
    proj = Path(sys.argv[1]) if len(sys.argv) > 1 else _survey()
    for name, value, unit in run(proj):
        print(f"{name} {value:.3f} {unit}" if unit != "pts" else f"{name} {value:.0f} {unit}")
