"""Where the georeferencing chunks run: this process, a local dask.distributed cluster
(``mobilemap run --workers N``) or a running scheduler (``--scheduler ADDRESS``).

:func:`chunk_runner` gives a context manager around a function ``map(fn, items)`` that yields
``fn(item)`` in the order of ``items``. On a cluster, at most ``window`` chunks are in flight,
so the memory of this process stays bounded whatever the survey's length; the chunks carry their
own trajectory segment (:mod:`mobilemap.georef.chunks`), nothing is scattered beforehand.
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from mobilemap.errors import ConfigError

__all__ = ["MapFn", "check_runner", "chunk_runner"]

MapFn = Callable[[Callable[[Any], Any], Iterable[Any]], Iterator[Any]]


def _in_process(fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
    return map(fn, items)


def _ordered(client: Any, window: int) -> MapFn:
    def run(fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        queue: deque[Any] = deque()
        try:
            for item in items:
                queue.append(client.submit(fn, item, pure=False))
                if len(queue) >= window:
                    yield queue.popleft().result()
            while queue:
                yield queue.popleft().result()
        finally:
            for f in queue:
                f.cancel()

    return run


def check_runner(workers: int | None, scheduler: str | None) -> None:
    """ConfigError for ``--workers`` and ``--scheduler`` together or fewer than 1 worker."""
    if workers is not None and scheduler is not None:
        raise ConfigError("--workers and --scheduler: give one of them, not both")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers {workers}: expected at least 1 worker process")


@contextlib.contextmanager
def chunk_runner(workers: int | None = None, scheduler: str | None = None) -> Iterator[MapFn]:
    """The ordered map of the chunks (see the module docstring).

    Parameters
    ----------
    workers : int, optional
        Start a local cluster of this many worker processes (one thread each) for the block.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``); its workers do the chunks.

    Raises
    ------
    ConfigError
        Both given, ``workers`` below 1, dask.distributed not installed, or no scheduler at
        the address.
    """
    if workers is None and scheduler is None:
        yield _in_process
        return
    check_runner(workers, scheduler)
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise ConfigError(
            "a distributed run needs dask.distributed: pip install 'mobilemap[dask]'"
        ) from exc
    with contextlib.ExitStack() as stack:
        if workers is not None:
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=40,
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            try:
                client = stack.enter_context(Client(scheduler, timeout=30))
            except OSError as exc:
                msg = f"--scheduler {scheduler}: no dask scheduler answers there ({exc})"
                raise ConfigError(msg) from exc
        n = max(1, len(client.scheduler_info().get("workers", {})))
        yield _ordered(client, 2 * n)
