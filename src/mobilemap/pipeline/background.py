"""A stage built in a child process while this process builds another one.

The trajectory reads none of the sync stage's files and the sync stage none of the trajectory's
(both read only the calibration before them), so ``mobilemap run`` builds the trajectory in a
child process while it decodes and time-stamps the scanner capture: on two cores the run takes
the longer of the two instead of their sum. The child is forked when this process runs no other
thread (no progress bar, numba's workers not started: nothing to re-import), else spawned.

Whatever goes wrong in the child (an error, a crash, an exception that does not pickle), the
stage is built again in this process, so the error the user sees is the one of a serial run.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["Background", "trajectory_built"]


def trajectory_built(root: Path, method: str, on_error: str) -> tuple[str, list[str], list, dict]:
    """The trajectory stage's build (summary, warnings, checks, accounting), for a child."""
    from mobilemap.pipeline.trajectory_step import compute_trajectory

    tr = compute_trajectory(root, method=method, on_error=on_error)  # type: ignore[arg-type]
    return f"{method}: {len(tr.trajectory)} epochs", list(tr.warnings), [], {}


def _context() -> Any:
    try:
        from numba.np.ufunc import parallel

        threads = bool(parallel._is_initialized)
    except (ImportError, AttributeError):
        threads = True
    # a fork copies the locks other threads hold (a progress bar's, numba's pool): only alone
    fork = sys.platform.startswith("linux") and not threads and threading.active_count() == 1
    return mp.get_context("fork" if fork else "spawn")


class Background:
    """``fn(*args)`` started in a child process; :meth:`result` its value (or ``fallback()``).

    ``MOBILEMAP_SERIAL=1`` in the environment runs nothing in the background (``fallback``
    builds it when asked).
    """

    def __init__(self, fn: Callable[..., Any], *args: Any) -> None:
        self._pool: Any = None
        self._job: Any = None
        if os.environ.get("MOBILEMAP_SERIAL") == "1":
            return
        try:
            self._pool = _context().Pool(1)
            self._job = self._pool.apply_async(fn, args)
        except OSError:  # no process to be had: build it in this one
            self.close()

    def result(self, fallback: Callable[[], Any]) -> Any:
        """The child's value; ``fallback()`` when it failed or none was started."""
        job, self._job = self._job, None
        try:
            if job is not None:
                return job.get()
        except Exception:  # noqa: BLE001 - rebuilt here: the serial run's own error, if any
            pass
        finally:
            self.close()
        return fallback()

    def close(self) -> None:
        """Stop the child (a run that stops early leaves nothing running)."""
        if self._pool is not None:
            if self._job is not None:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None
