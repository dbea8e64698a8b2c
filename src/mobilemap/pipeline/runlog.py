"""What a run did, stage by stage: :class:`RunResult`, ``products/run.log`` and ``run --json``.

Every stage line of ``run.log`` (``<UTC> <stage> ran|cached <s> s <summary>``) is followed by
its warnings (``  warning: ...``) and its accounting: per raw file the records read and those
rejected by reason (``  raw/scanner.pcap: 1234 records read, 5 rejected (truncated=5)``), the
shots timed, untimed and zero, the shots outside the trajectory and the points written. A cached
stage repeats what it reported when it was built.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mobilemap.io.report import ReadReport

__all__ = ["RunResult", "StageRun", "append_log", "report_accounting"]


@dataclass
class StageRun:
    """One stage of a run: whether it ran or was cached, its time, summary and accounting."""

    stage: str
    cached: bool
    elapsed_s: float
    summary: str
    outputs: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    failed_checks: list[str] = field(default_factory=list)
    accounting: dict[str, Any] = field(default_factory=dict)
    #: seconds of the parts of a stage that ran (georeference: plan, georeference, write)
    parts_s: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "stage": self.stage,
            "cached": self.cached,
            "elapsed_s": self.elapsed_s,
            "summary": self.summary,
            "outputs": [str(p) for p in self.outputs],
            "warnings": list(self.warnings),
            "failed_checks": list(self.failed_checks),
            "accounting": dict(self.accounting),
            "parts_s": dict(self.parts_s),
        }


@dataclass
class RunResult:
    """What :func:`mobilemap.pipeline.run.run_project` did, stage by stage."""

    project_dir: Path
    method: str
    stages: list[StageRun] = field(default_factory=list)
    reports: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def cloud_path(self) -> Path:
        return self.project_dir / "products" / "cloud.laz"

    @property
    def warnings(self) -> list[str]:
        return [f"{s.stage}: {w}" for s in self.stages for w in s.warnings]

    @property
    def failed_checks(self) -> list[str]:
        return [c for s in self.stages for c in s.failed_checks]

    def rejected(self) -> dict[str, int]:
        """Records rejected (or skipped) per raw file, over every stage (cached ones too)."""
        out: dict[str, int] = {}
        for s in self.stages:
            for name, acc in s.accounting.get("files", {}).items():
                n = int(sum(acc.get("rejected_by_reason", {}).values()))
                if n:
                    out[name] = out.get(name, 0) + n
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "project": str(self.project_dir),
            "method": self.method,
            "cloud": str(self.cloud_path),
            "stages": [s.to_dict() for s in self.stages],
            "warnings": self.warnings,
            "failed_checks": self.failed_checks,
            "rejected": self.rejected(),
            "reports": self.reports,
        }


def report_accounting(
    reports: dict[str, ReadReport], rel: Callable[[Path], str] = str
) -> dict[str, Any]:
    """``{"files": {source: {records, rejected_by_reason, ...}}}`` of the readers' reports.

    ``rel`` spells each source (relative to the project folder in a run).
    """
    files = {}
    for key, r in reports.items():
        files[f"{rel(Path(r.source))} ({key})"] = {
            "records": r.records,
            "rejected": r.rejected,
            "rejected_by_reason": dict(r.rejected_by_reason),
            "bytes_skipped": r.bytes_skipped,
            **{k: v for k, v in r.extra.items() if isinstance(v, int | float)},
        }
    return {"files": files}


def _accounting_lines(acc: dict[str, Any]) -> list[str]:
    lines = []
    for name, f in acc.get("files", {}).items():
        rej = ", ".join(f"{k}={v}" for k, v in sorted(f["rejected_by_reason"].items()))
        lines.append(
            f"{name}: {f['records']} records read, {f['rejected']} rejected"
            + (f" ({rej})" if rej else "")
            + (f", {f['bytes_skipped']} bytes skipped" if f.get("bytes_skipped") else "")
        )
    rest = {k: v for k, v in acc.items() if k != "files"}
    if rest:
        lines.append(", ".join(f"{k.replace('_', ' ')} {v}" for k, v in rest.items()))
    return lines


def append_log(products: Path, run: StageRun) -> None:
    """Append a stage's lines to ``products/run.log``."""
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    what = "cached" if run.cached else "ran"
    lines = [f"{stamp} {run.stage:<13} {what:<6} {run.elapsed_s:8.2f} s  {run.summary}"]
    lines += [f"    warning: {' '.join(w.split())}" for w in run.warnings]
    lines += [f"    check failed: {c}" for c in run.failed_checks]
    lines += [f"    {ln}" for ln in _accounting_lines(run.accounting)]
    with (products / "run.log").open("a") as fh:
        fh.write("\n".join(lines) + "\n")
