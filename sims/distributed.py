"""Scale-out of the Monte Carlo study on ``dask.distributed``.

Each task is one chunk of samples, :func:`quadgen.sims.montecarlo.driver.evaluate_chunk` (plan,
start, stop).  The plan is a few kilobytes of NumPy arrays and the parameter table; a worker
rebuilds the model from that table once per process (cached by the table's SHA-256), so a
cluster needs only the installed package.  Chunks come back as statistics
(:mod:`quadgen.sims.montecarlo.statistics`) and are reduced on the client as they complete, so
the client never holds every trajectory.

Default: an in-process ``LocalCluster`` (one single-threaded worker process per core, on
127.0.0.1, no dashboard).  ``--scheduler tcp://HOST:PORT`` uses a running cluster instead.  If a
worker dies, the scheduler runs its chunks again elsewhere; since every sample depends on its
index alone, the result is the same.
"""

from __future__ import annotations

import logging
import os
import time
import warnings

from quadgen.model.errors import QuadgenError, QuadgenWarning
from quadgen.model.extras import MissingExtraError, require, usable_cores


def default_workers() -> int:
    """One worker process per core of this machine."""
    return usable_cores()


def choose_executor(config) -> str:
    """``"local"`` or ``"dask"`` for ``config.executor`` (auto: Dask from DASK_THRESHOLD samples).

    Dask is the dask extra: ``--executor dask`` and ``--scheduler`` refuse without it, auto
    then runs in this process and says so in a warning.
    """
    from quadgen.sims.montecarlo import DASK_THRESHOLD

    if config.executor == "local" and config.scheduler:
        raise QuadgenError("--executor local runs in this process; it cannot be combined with --scheduler")
    if config.executor == "auto":
        if config.scheduler:
            require("dask.distributed", "simulate montecarlo --scheduler")
            return "dask"
        if config.samples < DASK_THRESHOLD:
            return "local"
        try:
            require("dask.distributed", "simulate montecarlo")
        except MissingExtraError as exc:
            warnings.warn(
                f"{exc}; --executor auto runs the {config.samples} samples in this process instead",
                QuadgenWarning,
                stacklevel=2,
            )
            return "local"
        return "dask"
    if config.executor == "dask":
        require(
            "dask.distributed",
            "simulate montecarlo --scheduler" if config.scheduler else "simulate montecarlo --executor dask",
        )
    return config.executor


def _warm(plan) -> int:
    """Build (or find) the plan's model in this worker process; returns the process id."""
    from quadgen.sims.montecarlo import functions_for

    functions_for(plan)
    return os.getpid()


def run_chunks(plan, spans, collect, scheduler: str | None, workers: int, threads: int):
    """Evaluate every ``(start, stop)`` chunk on Dask, calling ``collect(part)`` as each completes.

    Returns ``(label, workers, seconds)``: the seconds are those of the chunks, after every
    worker has built the model.
    """
    require("dask.distributed", "simulate montecarlo on Dask")  # one line, not a traceback, if missing
    from dask.distributed import Client, LocalCluster, as_completed

    from quadgen.sims.montecarlo import evaluate_chunk

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise QuadgenError(f"--scheduler {scheduler}: no Dask scheduler answers there ({exc})") from None
            label = f"dask {scheduler}"
        else:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=threads,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
            label = "dask LocalCluster"
        with client:
            if not client.scheduler_info()["workers"]:
                client.wait_for_workers(1, timeout=30)
            n_workers = len(client.run(_warm, plan))
            t0 = time.perf_counter()
            futures = [client.submit(evaluate_chunk, plan, start, stop, pure=False) for start, stop in spans]
            for future in as_completed(futures):
                collect(future.result())
                future.release()
            return label, n_workers, time.perf_counter() - t0
    finally:
        if cluster is not None:
            cluster.close()
