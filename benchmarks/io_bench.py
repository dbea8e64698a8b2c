"""Throughput and peak memory of every binary reader, on >= 100 MB generated files.

Prints one line per figure, ``<name> <value> <unit>`` (DESIGN.md section 7), e.g.
``ahrs440_read 412.3 MB/s``. Targets (issue "Foundation and readers"): AHRS440 and GX records at
least 100 MB/s, pcap reassembly at least 20 MB/s.

Usage: ``python benchmarks/io_bench.py [size_mb]``.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

BENCHES = ("bench_ahrs440", "bench_gx", "bench_pcap")


def main(argv: list[str]) -> None:
    size_mb = float(argv[1]) if len(argv) > 1 else 120.0
    for name in BENCHES:
        mod = importlib.import_module(name)
        for figure, value, unit in mod.run(size_mb=size_mb):
            print(f"{figure} {value:.1f} {unit}", flush=True)


if __name__ == "__main__":
    main(sys.argv)
