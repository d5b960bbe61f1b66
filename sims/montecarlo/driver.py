"""The driver of the Monte Carlo study: one chunk of samples (the Dask task) and :func:`run`.

:func:`evaluate_chunk` draws samples ``start .. stop - 1``, rolls them out and reduces them to
the statistics of :mod:`quadgen.sims.montecarlo.statistics`; it runs in this process
(``--executor local``) or on Dask workers (:mod:`quadgen.sims.distributed`).  :func:`run`
designs on the nominal vehicle, makes the plan, evaluates the chunks, reduces them as they
complete, and flies the nominal vehicle from the largest upset for reference.
"""

from __future__ import annotations

import math
import time

import numpy as np

from quadgen.sims.montecarlo.design import Design, functions_for, nominal_design
from quadgen.sims.montecarlo.rollout import rollout_feedback
from quadgen.sims.montecarlo.sampling import Plan, _initial_state, draw_sample, make_plan
from quadgen.sims.montecarlo.statistics import (
    ChunkResult,
    MonteCarloResult,
    Reducer,
    WorstCase,
    _histogram,
    measures,
    settle,
)
from quadgen.sims.progress import bar as progress_bar
from quadgen.sims.study_configs import MonteCarloConfig

DASK_THRESHOLD = 64  # samples; --executor auto runs fewer in this process (a cluster costs seconds)


def evaluate_chunk(plan: Plan, start: int, stop: int) -> ChunkResult:
    """Samples ``start`` .. ``stop - 1``: draw, roll out, reduce to statistics."""
    fns = functions_for(plan)
    drawn = [draw_sample(plan, i, fns.model) for i in range(start, stop)]
    values = np.array([d[0] for d in drawn])
    x0s = np.array([d[1] for d in drawn])
    states, first = rollout_feedback(
        fns,
        x0s,
        values,
        plan.K,
        plan.x_ref,
        plan.u_ref,
        plan.u_min,
        plan.u_max,
        plan.step,
        plan.n_sub,
        plan.steps,
        plan.threads,
    )
    pos, ang, alt, tilt = measures(plan, states, fns)
    recovered, settling, score = settle(plan, pos, ang, first)
    diverged = first >= 0
    env = plan.envelope_index
    order = sorted(range(stop - start), key=lambda j: (-score[j], j))[: plan.worst]
    worst = tuple((float(score[j]), start + j, alt[j, env].copy(), tilt[j, env].copy()) for j in order)
    initial = np.column_stack([np.degrees(ang[:, 0, :]), pos[:, 0, :]])
    with np.errstate(invalid="ignore"):
        final = np.max(np.abs(pos[:, -1, :]), axis=1)
    final[diverged | ~np.isfinite(final)] = np.inf
    return ChunkResult(
        np.arange(start, stop),
        values,
        initial,
        np.array([d[2] for d in drawn]),
        recovered,
        settling,
        score,
        np.where(diverged, first * plan.control_period, np.nan),
        final,
        _histogram(alt[:, env], plan.altitude_edges),
        _histogram(tilt[:, env], plan.tilt_edges),
        worst,
    )


def chunks_of(samples: int, chunk: int) -> list[tuple[int, int]]:
    return [(s, min(s + chunk, samples)) for s in range(0, samples, chunk)]


def run(config: MonteCarloConfig, progress=lambda msg: None, on_chunk=None) -> MonteCarloResult:
    """Design on the nominal vehicle, sample, roll out (locally or on Dask), reduce.

    ``on_chunk(done, total)`` is called on the client after every finished chunk (tests use it);
    a :class:`~quadgen.sims.progress.Reporter` as ``progress`` shows a bar of the vehicles done.
    """
    from quadgen.sims import distributed

    executor = distributed.choose_executor(config)  # first: it may refuse (Dask missing)
    design = nominal_design(config.params, config.control_period)
    plan = make_plan(config, design)
    draw_sample(
        plan, 0, design.functions.model
    )  # a spread that finds no physical vehicle fails here, before any cluster starts
    workers = config.workers or distributed.default_workers()
    # default chunk: one per 256 samples locally, about four tasks per worker on Dask (at most 500 samples)
    chunk = config.chunk or (
        min(config.samples, 256) if executor == "local" else max(1, min(500, math.ceil(config.samples / (4 * workers))))
    )
    spans = chunks_of(config.samples, chunk)
    progress(
        f"montecarlo: {config.samples} samples in {len(spans)} chunks, {executor}"
        + ("" if executor == "local" else f" ({config.scheduler or f'local cluster, {workers} workers'})")
    )
    reducer = Reducer()
    t0 = time.perf_counter()
    done = 0

    with progress_bar(progress, config.samples, "montecarlo", "vehicles") as advance:

        def collect(part: ChunkResult) -> None:
            nonlocal done
            reducer.add(part, plan.worst)
            done += 1
            advance(part.index.size)
            if on_chunk is not None:
                on_chunk(done, len(spans))

        if executor == "local":
            for start, stop in spans:
                collect(evaluate_chunk(plan, start, stop))
            label, n_workers, seconds = "local", 1, time.perf_counter() - t0
        else:
            label, n_workers, seconds = distributed.run_chunks(
                plan, spans, collect, config.scheduler, workers, config.threads
            )
    merged = reducer.merged()
    worst = []
    for score, index, alt, tilt in reducer.worst:
        j = int(np.searchsorted(merged["index"], index))
        worst.append(
            WorstCase(
                index,
                score,
                dict(zip(plan.parameter_names, merged["values"][j].tolist())),
                dict(zip(("roll_deg", "pitch_deg", "yaw_deg", "x_m", "y_m", "z_m"), merged["initial"][j].tolist())),
                bool(merged["recovered"][j]),
                None if math.isnan(merged["settling"][j]) else float(merged["settling"][j]),
                None if math.isnan(merged["diverged_at"][j]) else float(merged["diverged_at"][j]),
                alt,
                tilt,
            )
        )
    nominal = _nominal_run(plan, design)
    return MonteCarloResult(
        config,
        plan,
        label,
        n_workers,
        len(spans),
        seconds,
        **merged,
        altitude_hist=reducer.altitude_hist,
        tilt_hist=reducer.tilt_hist,
        worst=tuple(worst),
        **nominal,
    )


def _nominal_run(plan: Plan, design: Design) -> dict:
    """The nominal vehicle from the largest upset the distribution draws (every bound at +)."""
    tilt, offset, yaw = plan.upset
    x0 = _initial_state(plan, design.functions.model, (tilt, tilt, yaw), (offset, offset, offset))
    states, first = rollout_feedback(
        design.functions,
        x0[None, :],
        plan.nominal[None, :],
        plan.K,
        plan.x_ref,
        plan.u_ref,
        plan.u_min,
        plan.u_max,
        plan.step,
        plan.n_sub,
        plan.steps,
    )
    pos, ang, alt, tilt_deg = measures(plan, states, design.functions)
    recovered, settling, _ = settle(plan, pos, ang, first)
    env = plan.envelope_index
    return {
        "nominal_altitude": alt[0, env],
        "nominal_tilt": tilt_deg[0, env],
        "nominal_settling": float(settling[0]) if recovered[0] else None,
    }
