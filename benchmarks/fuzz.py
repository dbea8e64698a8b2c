"""Fuzzing of every binary reader and of the project.toml loader (issue 10, item 8).

Each reader gets ``--inputs`` inputs (default 1,000,000) made by a seeded mutator from small
seed files: real captures of ``../shared/realdata`` where there are some (u-blox logs, RTKLIB
.pos and .tag, SBET, LAS) and files written by mobilemap's own writers from a short simulated
survey (AHRS440, GX, pcap/pcapng of the scanner link, NMEA, UBX, LAZ, PLY, project.toml). A
mutation is one to eight of: bit flip, byte set to a random or a boundary value, truncation,
insertion of random bytes, duplication, deletion or swap of a slice, an integer field
overwritten with a boundary value, splicing with another seed; for the text formats also a
number replaced by another token and lines duplicated, deleted or swapped.

A failure is an input on which the reader raises anything other than a
:class:`mobilemap.errors.MobilemapError` (what a reader raises on purpose for bad input), takes
over ``--timeout-s`` (1 s) of CPU time (``slow``; CPU, not wall time, so that the load of a shared
machine is not counted against a reader), does not return within max(5 s, 5 x the timeout) of
wall time (``hang``), or kills its process (``crash``). Printed lines::

    <reader>_fuzz_inputs <n> inputs
    <reader>_fuzz_failures <n> failures
    <reader>_fuzz_wall <s> s

The first failures are described on stderr and, with ``--save DIR``, written there to be replayed
(``--replay FILE --reader NAME``). Every input is reproducible from ``--seed``, the reader and its
index. Memory is capped (``--max-memory-gb``) so that a length field that asks for terabytes ends
as a failure (MemoryError), not as a machine that swaps.

    python benchmarks/fuzz.py --inputs 2000            # a quick run
    python benchmarks/fuzz.py --readers ubx,nmea       # some readers only
    python benchmarks/fuzz.py --jobs 8                 # the same inputs over 8 processes
"""

from __future__ import annotations

import argparse
import os
import random
import re
import resource
import signal
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobilemap.errors import MobilemapError

ROOT = Path(__file__).resolve().parents[1]
REALDATA = Path(os.environ.get("MOBILEMAP_REALDATA", ROOT.parent / "shared" / "realdata"))
if not REALDATA.is_dir():
    REALDATA = Path("/work/shared/realdata")

INTERESTING_BYTES = (0x00, 0x01, 0x0A, 0x0D, 0x20, 0x24, 0x2A, 0x2C, 0x7F, 0x80, 0xB5, 0x62, 0xFF)
INTERESTING_INTS = (0, 1, -1, 2**7, 2**15 - 1, 2**16 - 1, 2**31 - 1, -(2**31), 2**32 - 1)
TEXT_TOKENS = (
    b"0", b"-1", b"1e308", b"-1e308", b"nan", b"inf", b"-0", b"", b"x", b"99999999999999999999",
    b"1.5", b'"s"', b"[]", b"{}", b"true", b"2147483648", b"-2147483649", b"1/1/1", b"00:00:60",
    b"9999/99/99", b"\xff\xfe", b",", b"*", b"$",
)  # fmt: skip
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?")


class _Hang(BaseException):
    """Raised by the timer in a reader that runs too long (a BaseException: none catches it)."""


def _on_alarm(signum: int, frame: Any) -> None:
    raise _Hang


# --- seeds ---


def _sim_survey(work: Path) -> Path:
    """A short simulated survey (its raw files are the seeds of the formats without real data)."""
    from mobilemap.sim.project import simulate_project

    out = work / "sim"
    simulate_project(out, scenario="boulevard", seed=7, duration_s=30.0, camera=False)
    return out


def _head(path: Path, n: int) -> bytes:
    with open(path, "rb") as fh:
        return fh.read(n)


def _pos_head(path: Path, n_rows: int) -> bytes:
    lines = path.read_bytes().splitlines(keepends=True)
    head = [ln for ln in lines if ln.startswith(b"%")]
    rows = [ln for ln in lines if not ln.startswith(b"%")]
    return b"".join(head + rows[:n_rows])


def build_seeds(work: Path) -> dict[str, list[tuple[str, bytes]]]:
    """Seed files per reader: (suffix, bytes), each a few kB so that a read is quick."""
    from mobilemap.io.gx import read_gx, write_gx
    from mobilemap.io.las import read_las, write_las
    from mobilemap.io.pcap import read_scanner_capture
    from mobilemap.io.ply import write_ply
    from mobilemap.io.scannerlink_writer import ScannerLinkWriter

    sim = _sim_survey(work)
    raw = sim / "raw"
    ub = REALDATA / "ublox-pyubx2"
    seeds: dict[str, list[tuple[str, bytes]]] = {}

    ubx_logs = sorted(ub.glob("pygpsdata-*.log")) if ub.is_dir() else []
    seeds["ubx"] = [(".ubx", _head(raw / "hs.ubx", 3000))]
    seeds["ubx"] += [(".ubx", p.read_bytes()[:4000]) for p in ubx_logs]
    seeds["nmea"] = [(".nmea", _head(raw / "rtk.nmea", 3000))]
    if ub.is_dir():
        seeds["nmea"] += [(".nmea", (ub / "pygpsdata-NMEA.log").read_bytes())]
        seeds["nmea"] += [(".nmea", _head(ub / "2023-4-17_82912_serial-COM3.ubx", 4000))]
    seeds["ahrs440"] = [(".bin", _head(raw / "ahrs.bin", 1500))]

    # one small GX file out of the simulated capture, and a capture of it in both formats
    cap = read_scanner_capture(raw / "scanner.pcap", on_error="skip").data
    gx_full = next(f.data for f in cap.files if f.complete and f.data)
    shots = read_gx(gx_full).data.shots
    gx_small = write_gx(None, shots.select(slice(0, 60)))
    seeds["gx"] = [(".gx", gx_small)]
    seeds["pcap"] = []
    for fmt in ("pcap", "pcapng"):
        p = work / f"seed.{fmt}"
        with ScannerLinkWriter(p, fmt=fmt, rng_seed=1, duplicate_prob=0.1) as w:  # type: ignore[arg-type]
            w.login(1.7e9)
            w.announce(1.7e9 + 1.0, "scan_000000.bin")
            w.transfer(1.7e9 + 1.002, "scan_000000.bin", gx_small, rate_bytes_per_s=8e6)
            w.announce(1.7e9 + 1.1, "scan_000001.bin")
        seeds["pcap"].append((f".{fmt}", p.read_bytes()))

    walk, drive = REALDATA / "gnss-imu-walk", REALDATA / "gnss-imu-drive"
    seeds["rtklib_pos"] = [(".pos", _pos_head(walk / "gnss_1730_sf.pos", 12))]
    seeds["rtklib_pos"] += [(".pos", _pos_head(drive / "gnss_1934_sf.pos", 12))]
    tag = next(iter(sorted(drive.glob("*.tag"))))
    seeds["rtklib_tag"] = [(".tag", _head(tag, 64 + 8 * 24))]
    seeds["sbet"] = [(".out", _head(REALDATA / "leeward" / "sbet.out", 136 * 12))]

    cloud = read_las(REALDATA / "leeward" / "points.las").data.select(slice(0, 25))
    seeds["las"] = [(".las", _head(REALDATA / "leeward" / "points.las", 375 + 34 * 25))]
    for suffix in (".las", ".laz"):
        p = work / f"seed{suffix}"
        write_las(p, cloud.replace(crs_wkt=""))
        seeds["las"].append((suffix, p.read_bytes()))
    seeds["ply"] = []
    for binary in (True, False):
        p = work / "seed.ply"
        write_ply(p, cloud, binary=binary)
        seeds["ply"].append((".ply", p.read_bytes()))
    seeds["project"] = [(".toml", (sim / "project.toml").read_bytes())]
    return seeds


# --- readers ---


def _readers() -> dict[str, tuple[bool, Callable[[Any, str], Any]]]:
    """name -> (reads bytes directly, call(source, on_error))."""
    from mobilemap.io.ahrs440 import read_ahrs440
    from mobilemap.io.gx import read_gx
    from mobilemap.io.las import read_las
    from mobilemap.io.nmea import read_nmea, read_zda
    from mobilemap.io.pcap import read_scanner_capture
    from mobilemap.io.ply import read_ply
    from mobilemap.io.rtklib import read_rtklib_pos, read_rtklib_tag
    from mobilemap.io.sbet import read_sbet
    from mobilemap.io.ubx import read_ubx
    from mobilemap.project import load_project

    def nmea(src: Any, pol: str) -> Any:
        read_zda(src, on_error=pol)  # type: ignore[arg-type]
        return read_nmea(src, on_error=pol)  # type: ignore[arg-type]

    def sbet(src: Any, pol: str) -> Any:
        return read_sbet(src, on_error=pol, week=2000)  # type: ignore[arg-type]

    return {
        "ubx": (True, lambda s, p: read_ubx(s, on_error=p)),
        "nmea": (True, nmea),
        "ahrs440": (True, lambda s, p: read_ahrs440(s, on_error=p)),
        "gx": (True, lambda s, p: read_gx(s, on_error=p)),
        "pcap": (True, lambda s, p: read_scanner_capture(s, on_error=p)),
        "rtklib_pos": (False, lambda s, p: read_rtklib_pos(s, on_error=p)),
        "rtklib_tag": (False, lambda s, p: read_rtklib_tag(s, on_error=p)),
        "sbet": (False, sbet),
        "las": (False, lambda s, p: read_las(s, on_error=p)),
        "ply": (False, lambda s, p: read_ply(s, on_error=p)),
        "project": (False, lambda s, p: load_project(s)),
    }


TEXT_READERS = frozenset({"nmea", "rtklib_pos", "project", "ply"})


# --- mutator ---


def mutate(rng: random.Random, data: bytes, pool: list[bytes], text: bool) -> bytes:
    """One to eight random edits of ``data`` (see the module docstring)."""
    b = bytearray(data)
    for _ in range(rng.choice((1, 1, 1, 2, 2, 3, 4, 8))):
        n = len(b)
        op = rng.randrange(13 if text else 10)
        if op == 0 and n:
            i = rng.randrange(n)
            b[i] ^= 1 << rng.randrange(8)
        elif op == 1 and n:
            b[rng.randrange(n)] = rng.randrange(256)
        elif op == 2 and n:
            b[rng.randrange(n)] = rng.choice(INTERESTING_BYTES)
        elif op == 3:
            del b[rng.randrange(n + 1) :]
        elif op == 4:
            i = rng.randrange(n + 1)
            b[i:i] = rng.randbytes(rng.choice((1, 2, 4, 16)))
        elif op == 5 and n:
            i = rng.randrange(n)
            j = min(n, i + rng.randrange(1, 200))
            k = rng.randrange(n + 1)
            b[k:k] = b[i:j]
        elif op == 6 and n:
            i = rng.randrange(n)
            del b[i : i + rng.randrange(1, 64)]
        elif op == 7 and pool:
            other = rng.choice(pool)
            i, j = rng.randrange(n + 1), rng.randrange(len(other) + 1)
            b[i:] = other[j:]
        elif op == 8 and n >= 8:
            size = rng.choice((1, 2, 4, 8))
            i = rng.randrange(n - size + 1)
            v = rng.choice(INTERESTING_INTS) if rng.random() < 0.8 else rng.getrandbits(63)
            b[i : i + size] = (v % (1 << (8 * size))).to_bytes(size, rng.choice(("little", "big")))
        elif op == 9 and n >= 4:
            i, j = sorted(rng.sample(range(n), 2))
            w = rng.randrange(1, min(64, j - i + 1) + 1)
            b[i : i + w], b[j : j + w] = b[j : j + w], b[i : i + w]
        elif op == 10:  # a number becomes another token
            nums = list(_NUMBER.finditer(b))
            if nums:
                m = rng.choice(nums)
                b[m.start() : m.end()] = rng.choice(TEXT_TOKENS)
        elif op in (11, 12):  # lines duplicated, deleted or swapped
            lines = bytes(b).splitlines(keepends=True)
            if len(lines) >= 2:
                i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
                how = rng.randrange(3)
                if how == 0:
                    lines.insert(j, lines[i])
                elif how == 1:
                    del lines[i]
                else:
                    lines[i], lines[j] = lines[j], lines[i]
                b = bytearray(b"".join(lines))
    return bytes(b)


# --- the run ---


@dataclass
class Outcome:
    inputs: int = 0
    failures: int = 0
    wall_s: float = 0.0
    kinds: dict[str, int] = field(default_factory=dict)
    examples: list[str] = field(default_factory=list)


def _one(
    call: Callable[[Any, str], Any], direct: bool, data: bytes, suffix: str, tmp: Path, pol: str
) -> None:
    if direct:
        call(data, pol)
        return
    path = tmp / ("project.toml" if suffix == ".toml" else f"input{suffix}")
    path.write_bytes(data)
    call(path, pol)


def make_input(
    name: str, seeds: list[tuple[str, bytes]], i: int, seed: int
) -> tuple[str, bytes, str]:
    """(suffix, bytes, on_error policy) of input ``i`` of reader ``name``."""
    rng = random.Random(f"{seed}:{name}:{i}")
    suffix, base = seeds[i % len(seeds)]
    r = rng.random()
    if r < 0.001:
        data = base
    elif r < 0.003:
        data = rng.randbytes(rng.randrange(0, 2000))
    else:
        data = mutate(rng, base, [d for _, d in seeds], name in TEXT_READERS)
    return suffix, data, "raise" if rng.random() < 0.5 else "skip"


def fuzz_reader(
    name: str,
    seeds: list[tuple[str, bytes]],
    n: int,
    *,
    seed: int,
    tmp: Path,
    timeout_s: float,
    save: Path | None,
    keep_examples: int = 5,
    start: int = 0,
) -> Outcome:
    """Inputs ``start`` to ``start + n - 1`` of reader ``name``.

    Each input is a function of (``seed``, ``name``, its index) alone, so that a run split over
    processes reads the same inputs.
    """
    direct, call = _readers()[name]
    out = Outcome()
    t_start = time.perf_counter()
    at = tmp / "at"  # the input being read: what a crashed process was reading
    for i in range(start, start + n):
        suffix, data, pol = make_input(name, seeds, i, seed)
        at.write_text(str(i))
        kind = ""
        t0 = time.process_time()  # CPU time: a shared machine's load is not the reader's
        signal.setitimer(signal.ITIMER_REAL, max(timeout_s * 5, 5.0))
        try:
            _one(call, direct, data, suffix, tmp, pol)
        except MobilemapError:
            pass
        except _Hang:
            kind = "hang"
        except Exception as exc:  # noqa: BLE001 - what the fuzzer is looking for
            kind = f"{type(exc).__name__}"
            detail = "".join(traceback.format_exception_only(exc)).strip()
            where = traceback.extract_tb(exc.__traceback__)[-1]
            kind += f" at {Path(where.filename).name}:{where.lineno}"
            if len(out.examples) < keep_examples and kind not in out.kinds:
                out.examples.append(f"{name} input {i} ({pol}): {kind}: {detail[:300]}")
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        took = time.process_time() - t0
        if not kind and took > timeout_s:
            kind = "slow"
            if len(out.examples) < keep_examples and kind not in out.kinds:
                msg = f"{took:.2f} s CPU, over {timeout_s} s"
                out.examples.append(f"{name} input {i} ({pol}): {msg}")
        if kind:
            out.failures += 1
            out.kinds[kind] = out.kinds.get(kind, 0) + 1
            if save is not None and out.kinds[kind] <= 3:
                tag = re.sub(r"[^\w.]+", "_", kind)
                (save / f"{name}-{i}-{pol}-{tag}{suffix}").write_bytes(data)
        out.inputs += 1
    out.wall_s = time.perf_counter() - t_start
    return out


_Part = tuple[str, list[tuple[str, bytes]], int, int, argparse.Namespace, Path]


def _fuzz_part(job: _Part, conn: Any) -> None:
    name, seeds, start, n, args, tmp = job
    tmp.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGALRM, _on_alarm)
    _warm_up(name, seeds, tmp)
    kw = {"seed": args.seed, "tmp": tmp, "timeout_s": args.timeout_s, "save": args.save}
    conn.send(fuzz_reader(name, seeds, n, start=start, **kw))
    conn.close()


def _fuzz_parallel(
    name: str, seeds: list[tuple[str, bytes]], args: argparse.Namespace, work: Path
) -> Outcome:
    """The reader's inputs split in ``--jobs`` contiguous index ranges, one process each.

    A process that dies (an abort in compiled code, the kernel's OOM killer) is a failure of
    kind ``crash`` at the input it was reading; the range goes on after it in a new process.
    """
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    jobs = max(1, args.jobs)
    bounds = np.linspace(0, args.inputs, jobs + 1).astype(int)
    todo = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
    out = Outcome()
    t0 = time.perf_counter()
    running: list[tuple[Any, Any, int, int, Path]] = []
    serial = 0
    while todo or running:
        while todo and len(running) < jobs:
            a, b = todo.pop(0)
            tmp = work / f"in-{name}-{serial}"
            serial += 1
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_fuzz_part, args=((name, seeds, a, b - a, args, tmp), send))
            proc.start()
            send.close()
            running.append((proc, recv, a, b, tmp))
        proc, recv, a, b, tmp = running.pop(0)
        try:
            part: Outcome | None = recv.recv()
        except EOFError:
            part = None
        proc.join()
        if part is not None:
            out.inputs += part.inputs
            out.failures += part.failures
            for k, v in part.kinds.items():
                out.kinds[k] = out.kinds.get(k, 0) + v
            out.examples += part.examples[: max(0, 5 - len(out.examples))]
            continue
        at = tmp / "at"
        i = int(at.read_text()) if at.is_file() else a
        out.inputs += i - a + 1  # the inputs before the crash are lost from the tallies of
        out.failures += 1  # other kinds: rare enough (a crash is fixed before a long run)
        kind = f"crash (exit code {proc.exitcode})"
        out.kinds[kind] = out.kinds.get(kind, 0) + 1
        suffix, data, pol = make_input(name, seeds, i, args.seed)
        if len(out.examples) < 5:
            out.examples.append(f"{name} input {i} ({pol}): {kind}")
        if args.save is not None:
            (args.save / f"{name}-{i}-{pol}-crash{suffix}").write_bytes(data)
        if i + 1 < b:
            todo.insert(0, (i + 1, b))
    out.wall_s = time.perf_counter() - t0
    return out


def _warm_up(name: str, seeds: list[tuple[str, bytes]], tmp: Path) -> None:
    """The reader once on each seed before the timed inputs of a worker.

    Without it the worker's first input pays numba's compilation (or cache load), over a second
    of CPU, and is counted ``slow`` although the reader is not. Done in each worker, not once
    before the fork: the readers start threads (numba, lazrs) and a process forked from a
    threaded one can deadlock on a lock a vanished thread held.
    """
    direct, call = _readers()[name]
    for suffix, data in seeds:
        for pol in ("raise", "skip"):
            try:
                _one(call, direct, data, suffix, tmp, pol)
            except MobilemapError:
                pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inputs", type=int, default=1_000_000, help="inputs per reader")
    ap.add_argument("--readers", default="", help="comma-separated subset (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1, help="processes per reader (same inputs)")
    ap.add_argument("--timeout-s", type=float, default=1.0)
    ap.add_argument("--save", type=Path, default=None, help="folder for failing inputs")
    ap.add_argument("--max-memory-gb", type=float, default=3.0)
    ap.add_argument("--replay", type=Path, default=None, help="read one saved input, show errors")
    ap.add_argument("--reader", default="", help="the reader of --replay")
    args = ap.parse_args(argv)

    limit = int(args.max_memory_gb * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    signal.signal(signal.SIGALRM, _on_alarm)
    warnings.simplefilter("ignore")
    np.seterr(all="ignore")
    readers = _readers()

    if args.replay is not None:
        direct, call = readers[args.reader]
        with tempfile.TemporaryDirectory() as td:
            for pol in ("raise", "skip"):
                try:
                    _one(call, direct, args.replay.read_bytes(), args.replay.suffix, Path(td), pol)
                    print(f"{pol}: read")
                except MobilemapError as exc:
                    print(f"{pol}: {type(exc).__name__}: {exc}")
        return 0

    names = [s for s in args.readers.split(",") if s] or list(readers)
    unknown = [s for s in names if s not in readers]
    if unknown:
        ap.error(f"unknown readers {unknown}; expected some of {list(readers)}")
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
    total = 0
    with tempfile.TemporaryDirectory(dir="/dev/shm" if Path("/dev/shm").is_dir() else None) as td:
        work = Path(td)
        seeds = build_seeds(work)
        for name in names:
            res = _fuzz_parallel(name, seeds[name], args, work)
            total += res.failures
            print(f"{name}_fuzz_inputs {res.inputs} inputs")
            print(f"{name}_fuzz_failures {res.failures} failures")
            print(f"{name}_fuzz_wall {res.wall_s:.1f} s", flush=True)
            for k, v in sorted(res.kinds.items(), key=lambda kv: -kv[1]):
                print(f"  {name}: {v} x {k}", file=sys.stderr)
            for ex in res.examples:
                print(f"  {ex}", file=sys.stderr)
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
