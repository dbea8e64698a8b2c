"""Throughput of the scanner-link capture reader on a >= 100 MB simulated capture.

``run(size_mb)`` writes a capture of ``size_mb`` MB of scanner files with
:class:`~mobilemap.io.scannerlink_writer.ScannerLinkWriter` (5 % reordered and 1 % duplicated
segments), then times :func:`~mobilemap.io.pcap.read_scanner_capture` on it and measures the peak
memory of the read: the growth of the peak resident set size of a fresh process while it reads (so
mapped file pages count). Figures are MB (10**6 bytes) of capture file per second of reading.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mobilemap.io.pcap import read_scanner_capture
from mobilemap.io.scannerlink_writer import ScannerLinkWriter

#: Size of one simulated .bin file (a pair of 1000-point columns at 36 bytes a point), bytes.
FILE_BYTES = 72_000


def make_capture(path: Path, size_mb: float, *, seed: int = 0, fmt: str = "pcap") -> int:
    """Write a capture holding about ``size_mb`` MB of file data; return the number of files."""
    rng = np.random.default_rng(seed)
    n_files = max(1, int(size_mb * 1e6 / FILE_BYTES))
    block = rng.bytes(FILE_BYTES + n_files)
    with ScannerLinkWriter(
        path,
        fmt=fmt,
        rng_seed=seed,
        reorder_prob=0.05,
        duplicate_prob=0.01,  # type: ignore[arg-type]
    ) as w:
        w.login(1.7e9)
        t = 1.7e9 + 1.0
        for i in range(n_files):
            name = f"scan_{i:06d}.bin"
            w.announce(t, name)
            w.transfer(t + 0.002, name, block[i : i + FILE_BYTES], rate_bytes_per_s=8e6)
            t += 0.05
    return n_files


_CHILD = """
import sys
from mobilemap.io.pcap import read_scanner_capture

def hwm():
    # VmHWM (peak RSS of this process image, KiB); ru_maxrss would inherit the parent's peak
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

before = hwm()
res = read_scanner_capture(sys.argv[1])
print(hwm() - before)
"""


def _peak_rss_growth(path: Path) -> float:
    """Peak RSS growth (bytes) of a fresh interpreter while it reads ``path``."""
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def run(size_mb: float = 120) -> list[tuple[str, float, str]]:
    """Write a capture of ``size_mb`` MB, read it, return throughput and peak memory figures."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scanner.pcap"
        n_files = make_capture(path, size_mb)
        mb = path.stat().st_size / 1e6
        t0 = time.perf_counter()
        res = read_scanner_capture(path)
        dt = time.perf_counter() - t0
        if len(res.data.files) != n_files or res.report.rejected:
            raise RuntimeError(f"benchmark capture misread: {res.report.summary()}")
        del res
        peak = _peak_rss_growth(path)
    return [
        ("pcap_read", mb / dt, "MB/s"),
        ("pcap_peak_mem", peak / 1e6, "MB"),
        ("pcap_capture_size", mb, "MB"),
    ]


if __name__ == "__main__":
    size = float(sys.argv[1]) if len(sys.argv) > 1 else 120.0
    for name, value, unit in run(size):
        print(f"{name} {value:.1f} {unit}")
