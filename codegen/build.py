"""``quadgen build``: regenerate everything for one parameter file, atomically.

Writes into a temporary folder beside the output folder: the C header and source, the
serialized CasADi functions, ``model.json`` and the manifest of them all.  The output folder
must be absent, empty or an earlier build (:mod:`quadgen.codegen.output_paths`); anything else
is refused before any work is done, so a build never removes a file that it did not write.  The C is compiled under the strict warning
flags and verified against CasADi before the folder is moved into place, so a failed build
(bad parameters, infeasible hover, a compiler error, a verification mismatch) leaves the
previous output untouched.  The same parameter file always gives the same bytes.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadgen.codegen.c_runtime import BATCH_DONE, WARNING_FLAGS, CModel, compile_check, host_optimization, simd_flags
from quadgen.codegen.functions import ModelFunctions, parameter_rule
from quadgen.codegen.linearize import LinearModel, error_states, state_error_function
from quadgen.codegen.options import codegen_options
from quadgen.codegen.output_paths import MANIFEST, check_build_folder, manifest_text
from quadgen.codegen.pipeline import generate
from quadgen.codegen.trim import TrimResult, limit_violation, steady_speed
from quadgen.model.airframe import effectiveness_rank
from quadgen.model.errors import QuadgenError
from quadgen.model.parameters import NUMERIC_PARAMETERS, Parameters
from quadgen.model.signals import SignalKind

MODEL_JSON = "model.json"
VERIFY_POINTS = 64
VERIFY_SEED = 1234
VERIFY_DT = 0.01  # [s] the step of the step and simulate checks, or half the RK4 limit below it (verify_dt)
VERIFY_DT_NO_TRIM = 1e-4  # [s] the same for a vehicle without a hover trim, whose linearisation is not made
VERIFY_STEPS = 5  # P_simulate's rows against CasADi's step applied as many times
VERIFY_VEHICLES = 3  # P_batch.c's batches: this many runs in one call, each at its own parameters
VERIFY_SUB = 2  # P_simulate_feedback: RK4 steps per control period (VERIFY_STEPS periods)
# Relative agreement of the double build with CasADi: same operations in the same order.
DOUBLE_RTOL = 1e-12
# Float build: float32 rounding (eps 1.2e-7) over the ~100 operations of a row.
FLOAT_RTOL = 2e-5


@dataclass(frozen=True)
class BuildResult:
    """What a build wrote and from what.

    ``trim`` is the solved equilibrium even where the vehicle cannot hold it; then
    ``no_hover`` says why (the voltage or speed hover needs) and ``linear`` is None.
    """

    out_dir: Path
    files: tuple[str, ...]
    trim: TrimResult
    linear: LinearModel | None
    functions: ModelFunctions
    verified_points: int

    @property
    def no_hover(self) -> str | None:
        return limit_violation(self.functions.model.params, self.trim)

    def as_dict(self) -> dict:
        """What ``quadgen build --json`` prints: the folder, its files, the verification, and the
        facts of the summary as ``model.json`` holds them (trim, eigenvalues, rank, step limit)."""
        description = model_description(self.functions, self.trim, self.linear)
        keys = (
            "parameter_file",
            "parameter_sha256",
            "configuration",
            "codegen",
            "trim",
            "no_hover_trim",
            "eigenvalues",
            "controllability_rank",
            "max_stable_dt",
        )
        return {
            "out_dir": str(self.out_dir),
            "files": list(self.files),
            "verified_points": self.verified_points,
            "compiler_flags": list(WARNING_FLAGS),
            **{key: description[key] for key in keys},
        }


def model_description(functions: ModelFunctions, trim: TrimResult, lin: LinearModel | None) -> dict:
    """The content of ``model.json``: parameters with units, derived values, names, trim, A, B.

    For a vehicle that cannot hover (``lin`` is None) trim, A, B and the values from them are
    null, and ``no_hover_trim`` says why (the voltage or speed hover would need).
    """
    model = functions.model
    p = model.params
    options = codegen_options(p)
    no_hover = limit_violation(p, trim)
    hover = no_hover is None
    if hover != (lin is not None):
        raise ValueError("model_description: lin must be given exactly when the vehicle can hover")
    linear = lin.as_dict() if hover else {}
    effectiveness = p.effectiveness()
    return {
        "generator": "quadgen",
        "parameter_file": p.provenance,
        "parameter_sha256": p.sha256,
        "configuration": {
            "rotation": p.options.rotation,
            "inputs": p.options.inputs,
            "frame": p.options.frame,
            "inductance": p.options.inductance,
        },
        "codegen": {
            "prefix": options.prefix,
            "substeps": options.substeps,
            "real": options.real,
        },
        "parameters": [
            {
                "key": f"{s.section}.{s.key}",
                "value": p[s.key],
                "unit": s.unit or "1",
                "description": s.description,
                "source": p.origin(s.key),
            }
            for s in NUMERIC_PARAMETERS
            if s.key in p.values  # body.l is absent where [[rotor]] tables place the rotors
        ],
        "derived": [{"name": q.name, "value": q.value, "unit": q.unit, "formula": q.formula} for q in p.derived()],
        "states": [{"name": s.name, "unit": s.unit, "description": s.description} for s in model.states],
        # The error state e = x (-) x_ref of A, B and P_state_error: the states themselves in the Euler forms.
        "error_states": [{"name": n, "unit": u} for n, u, _ in error_states(model)],
        "inputs": [{"name": s.name, "unit": s.unit, "description": s.description} for s in model.inputs],
        "model_parameters": [{"name": q.name, "value": q.value, "unit": q.unit} for q in model.parameters],
        "rotors": [
            {
                "index": r.index,
                "x_B_m": r.position[0],
                "y_B_m": r.position[1],
                "z_B_m": r.position[2],
                "axis": list(r.axis),
                "spin": r.spin,
                **({} if p.has_uniform_rotors else {"b": c.b, "d": c.d, "J_rot": c.J_rot}),
            }
            for r, c in zip(p.geometry, p.rotor_coefficients)
        ],
        # E (6 x N): rows F_x, F_y, F_z [N], M_x, M_y, M_z [N m] per newton of rotor thrust, body axes.
        "effectiveness": effectiveness.tolist(),
        "effectiveness_rank": effectiveness_rank(effectiveness),
        "actuator_limits": _actuator_limits(p),
        "trim": trim.as_dict() if hover else None,
        "no_hover_trim": no_hover,
        # A, B, eigenvalues and rank as LinearModel.as_dict writes them (quadgen linearize --json).
        # max_stable_dt is per RK4 sub-step; the C's P_MAX_STABLE_DT is per call (substeps x this).
        **{key: linear.get(key) for key in ("A", "B", "eigenvalues", "controllability_rank", "max_stable_dt")},
    }


def _actuator_limits(p: Parameters) -> dict:
    """V_nom and the rotors' largest steady speed [rad/s] at it: one number, or one per rotor
    (``max_rotor_speeds_rad_s``) where rotors have their own propellers; and the inputs' box
    limits in their units (``inputs_min``, ``inputs_max``: [0, 1] for motor commands), where the
    mode has them."""
    limits = {"V_nom_V": p["V_nom"], "max_rotor_speed_rad_s": steady_speed(p, p["V_nom"])}
    if not p.has_uniform_rotors:
        speeds = [steady_speed(p, p["V_nom"], r.index) for r in p.geometry]
        limits.update(max_rotor_speed_rad_s=min(speeds), max_rotor_speeds_rad_s=speeds)
    box = p.options.mode.actuator_limits(p)
    if box is not None:
        limits.update(inputs_min=list(box.u_min), inputs_max=list(box.u_max))
    return limits


def random_operating_points(functions: ModelFunctions, trim: TrimResult, n: int, seed: int):
    """Seeded states and inputs around the trim: tilts to 0.5 rad (the quaternion form: q + 0.5 per
    entry, normalised), rates to 1 rad/s, inputs +-30 %.

    ``trim`` may be beyond the actuator limits (an infeasible vehicle): the points are still
    around the equilibrium the equations have.
    """
    model = functions.model
    rng = np.random.default_rng(seed)
    xs = np.tile(trim.x, (n, 1)) + rng.uniform(-0.5, 0.5, (n, model.nx))
    for i in model.mode_state_indices:  # motor states: +-30 % of their trim value (speeds stay > 0)
        xs[:, i] = trim.x[i] * rng.uniform(0.7, 1.3, n)
    quaternion = list(model.state_indices(SignalKind.ATTITUDE_QUATERNION))
    if quaternion:  # the quaternion form's attitude: the perturbed q, normalised (every state has |q| = 1)
        xs[:, quaternion] /= np.linalg.norm(xs[:, quaternion], axis=1, keepdims=True)
    us = np.tile(trim.u, (n, 1)) * rng.uniform(0.7, 1.3, (n, model.nu))
    # Inputs the actuators can produce (wrench mode: the wrench of rotor speeds near hover).
    us = model.mode.realisable_inputs(model, us, trim.rotors[0].speed, rng)
    return xs, us


def verify_dt(lin: LinearModel | None, substeps: int) -> float:
    """The step [s] of the step and simulate checks: half the RK4 limit of one P_step call
    (``substeps`` sub-steps) where the linearisation has one (a stiff motor's inductance can put
    it well below 1 ms), else 0.01 s, or VERIFY_DT_NO_TRIM without a linearisation.  The
    arithmetic compared is the same for any dt; a stable one keeps the states finite."""
    if lin is None:
        return VERIFY_DT_NO_TRIM
    if not np.isfinite(lin.max_stable_dt):
        return VERIFY_DT
    return min(VERIFY_DT, 0.5 * lin.max_stable_dt * substeps)


def scaled_parameters(model, nominal: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """(n, n_p): the parameters ``nominal`` scaled by ``factors`` near 1, one per row (shape (n,))
    or one per entry (shape (n, n_p)), keeping every rule of P_params_check: a positive value
    stays positive, and a fraction in [0, 1] (thrust_model_factor) is scaled by
    min(factor, 1/factor), so that it stays at most 1."""
    factors = np.asarray(factors, dtype=float)
    factors = factors[:, None] if factors.ndim == 1 else factors
    fraction = np.array([parameter_rule(model, q.name) == "fraction" for q in model.parameters])
    return nominal * np.where(fraction, np.minimum(factors, 1 / factors), factors)


def verify_c(
    cmodel: CModel, functions: ModelFunctions, trim: TrimResult, n: int = VERIFY_POINTS, dt: float = VERIFY_DT
) -> int:
    """Compare every function of the compiled C with its CasADi twin at ``n`` seeded operating
    points (:func:`random_operating_points`); raise QuadgenError naming the function and the point
    at the first mismatch.  Returns ``n``.

    At each point: P_dynamics, P_step over ``dt`` [s], P_jacobian (A and B), P_state_error against
    the next point, P_simulate over VERIFY_STEPS steps (CasADi's step applied as often), and the
    _p forms (P_dynamics_p, P_step_p, P_jacobian_p, P_jacobian_params, P_simulate_p) at the file's
    parameters and at all of them scaled by one factor in [0.9, 1.1] (:func:`scaled_parameters`,
    which keeps every rule of P_params_check), with P_params_check accepting both.  Then P_batch.c's batches
    (:func:`verify_batches`).  Agreement: DOUBLE_RTOL or FLOAT_RTOL of each output's largest
    entry (the double build is the same operations in the same order)."""
    model = functions.model
    rtol = DOUBLE_RTOL if cmodel.dtype == np.float64 else FLOAT_RTOL
    xs, us = random_operating_points(functions, trim, n, VERIFY_SEED)
    nominal = np.array([q.value for q in model.parameters], dtype=float)
    scaled = scaled_parameters(model, nominal, np.random.default_rng(VERIFY_SEED + 1).uniform(0.9, 1.1, n))
    error = state_error_function(model)

    for k, (x, u) in enumerate(zip(xs, us)):
        x_ref = xs[(k + 1) % n]
        held = np.tile(u, (VERIFY_STEPS, 1))
        pairs = [
            ("dynamics", cmodel.dynamics(x, u), functions.dynamics(x, u)),
            ("step", cmodel.step(x, u, dt), functions.step(x, u, dt)),
            *zip(("jacobian A", "jacobian B"), cmodel.jacobian(x, u), functions.jacobian(x, u)),
            ("state_error", cmodel.state_error(x, x_ref), error(x, x_ref)),
            ("simulate", cmodel.simulate(x, held, dt), _casadi_rows(functions.step, x, u, dt)),
        ]
        for p in (nominal, scaled[k]):
            if cmodel.params_check(p) != 0:
                raise QuadgenError(f"generated C: params_check refuses the parameters {p.tolist()}")
            pairs += [
                ("dynamics_p", cmodel.dynamics_p(x, u, p), functions.dynamics_p(x, u, p)),
                ("step_p", cmodel.step_p(x, u, dt, p), functions.step_p(x, u, dt, p)),
                *zip(("jacobian_p A", "jacobian_p B"), cmodel.jacobian_p(x, u, p), functions.jacobian_p(x, u, p)),
                ("jacobian_params", cmodel.jacobian_params(x, u, p), functions.jacobian_params(x, u, p)),
                ("simulate_p", cmodel.simulate_p(x, held, dt, p), _casadi_rows(functions.step_p, x, u, dt, p)),
            ]
        _compare(pairs, rtol, f"at x = {x.tolist()}, u = {u.tolist()}")
    verify_batches(cmodel, functions, xs[:VERIFY_VEHICLES], us[:VERIFY_VEHICLES], scaled[:VERIFY_VEHICLES], dt)
    return n


def _casadi_rows(step, x, u, dt: float, *p) -> np.ndarray:
    """(VERIFY_STEPS + 1, nx): x, then CasADi's ``step`` (or ``step_p`` at ``p``) applied
    VERIFY_STEPS times with u held, the reference of P_simulate, P_simulate_p and the batches."""
    rows = [np.asarray(x, float)]
    for _ in range(VERIFY_STEPS):
        rows.append(np.array(step(rows[-1], u, dt, *p)).ravel())
    return np.array(rows)


def _compare(pairs, rtol: float, where: str) -> None:
    for name, got, want in pairs:
        got, want = np.asarray(got, float), np.array(want, float).reshape(np.shape(got))
        scale = np.max(np.abs(want)) + 1.0
        if not np.all(np.abs(got - want) <= rtol * (np.abs(want) + scale)):
            raise QuadgenError(f"generated C disagrees with CasADi in {name} {where}")


def verify_batches(cmodel: CModel, functions: ModelFunctions, xs, us, ps, dt: float) -> None:
    """P_simulate_batch and P_simulate_feedback of P_batch.c, and P_simulate_batch_soa and
    P_step_batch_soa of P_simd.c (its scalar path, and its AVX2 kernel where the CPU runs it),
    against CasADi: one call for the
    vehicles ``xs`` (their start states), ``us`` (each one's input) and ``ps`` (each one's
    parameters, so that p[i] reaches run i), and P_simulate_batch once more with p = NULL (the
    file's values for all).  The open loop holds each input over VERIFY_STEPS steps of ``dt``
    (CasADi's step_p applied as often); the closed loop runs VERIFY_STEPS control periods of
    VERIFY_SUB steps under u = clip(u_i - K e, u_min, u_max), e = x (-) x_ref (CasADi's
    state_error), u_ref the first vehicle's input, a box of 1e-3 of the inputs' scale around it
    (inputs the actuators can produce in every mode), a seeded K whose K e crosses its bounds,
    and x_ref the second vehicle's start.  Every run must finish finite (status P_BATCH_DONE)."""
    model = functions.model
    rtol = DOUBLE_RTOL if cmodel.dtype == np.float64 else FLOAT_RTOL
    error = state_error_function(model)
    n = len(xs)
    nominal = np.array([q.value for q in model.parameters], dtype=float)
    held = np.repeat(np.asarray(us, float)[:, None, :], VERIFY_STEPS, axis=1)
    x_ref = xs[1 % n]
    scale = float(np.max(np.abs(us)))
    K = np.random.default_rng(VERIFY_SEED + 2).uniform(-1.0, 1.0, (model.nu, cmodel.ne)) * (1.5e-3 * scale)
    u_ref = np.asarray(us[0], float)  # shared by the runs, as x_ref
    lo, hi = u_ref - 1e-3 * scale, u_ref + 1e-3 * scale

    def closed_loop(x, p):
        rows = [np.asarray(x, float)]
        for _ in range(VERIFY_STEPS):
            e = np.array(error(rows[-1], x_ref)).ravel()
            u = np.fmin(np.fmax(u_ref - K @ e, lo), hi)
            x = rows[-1]
            for _ in range(VERIFY_SUB):
                x = np.array(functions.step_p(x, u, dt, p)).ravel()
            rows.append(x)
        return np.array(rows)

    pairs = []
    rows = [_casadi_rows(functions.step_p, x, u, dt, p) for x, u, p in zip(xs, us, ps)]
    default_rows = [_casadi_rows(functions.step_p, x, u, dt, nominal) for x, u in zip(xs, us)]
    states, status = cmodel.simulate_batch(xs, held, dt, ps, threads=1, path="batch")
    default_states, default_status = cmodel.simulate_batch(xs, held, dt, None, threads=1, path="batch")
    pairs += [("simulate_batch", states, rows), ("simulate_batch", default_states, default_rows)]
    statuses = [status, default_status]
    # P_simd.c's SoA batches, on each path this machine runs (the AVX2 kernel within DOUBLE_RTOL:
    # libmvec's sin and cos are within 4 ulp of libm's, over VERIFY_STEPS steps).
    for path in ("scalar", "avx2") if cmodel.has_simd else ():
        if path == "avx2" and cmodel.simd_path != "avx2":
            continue
        x_soa, u_soa = np.ascontiguousarray(np.asarray(xs, float).T), np.ascontiguousarray(held.transpose(1, 2, 0))
        soa, soa_status = cmodel.simulate_batch_soa(x_soa, u_soa, dt, ps, threads=1, path=path)
        soa_default, soa_default_status = cmodel.simulate_batch_soa(x_soa, u_soa, dt, None, threads=1, path=path)
        pairs += [
            (f"simulate_batch_soa ({path})", soa.transpose(2, 0, 1), rows),
            (f"simulate_batch_soa ({path})", soa_default.transpose(2, 0, 1), default_rows),
        ]
        step, step_status = cmodel.step_batch_soa(np.asarray(xs, float).T, np.asarray(us, float).T, dt, ps, path=path)
        pairs += [(f"step_batch_soa ({path})", step.T, [r[1] for r in rows])]
        statuses += [soa_status, soa_default_status, step_status]
    loop_states, loop_status = cmodel.simulate_feedback(
        xs, K, x_ref, u_ref, lo, hi, dt, VERIFY_SUB, VERIFY_STEPS, ps, threads=1
    )
    pairs += [("simulate_feedback", loop_states, [closed_loop(x, p) for x, p in zip(xs, ps)])]
    statuses += [loop_status]
    if any(np.any(np.asarray(s) != BATCH_DONE) for s in statuses):
        raise QuadgenError(f"generated C: a verification batch stopped on a non-finite state (status {statuses})")
    _compare(pairs, rtol, f"for the vehicles x0 = {np.asarray(xs).tolist()}")


def build(params: Parameters, out_dir: Path, verify: bool = True) -> BuildResult:
    """Regenerate ``out_dir`` for ``params`` (:func:`quadgen.codegen.pipeline.generate`, then the
    files, the compiled C's verification against CasADi and the manifest); the old folder
    survives any failure."""
    out_dir = check_build_folder(out_dir)
    if verify:
        host_optimization()  # a bad $QUADGEN_HOST_OPT before the work, not after it
    generated = generate(params)  # the pipeline of compile_model and the FMU too
    generated.warn(stacklevel=2)
    functions, trim, lin, sources = generated.functions, generated.trim, generated.lin, generated.sources
    options = codegen_options(params)
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    except OSError as exc:
        raise QuadgenError(f"output folder {out_dir}: cannot write beside it ({exc.strerror})") from None
    try:
        source_path = sources.write(staging)  # P.h, P.c and the host batches P_batch.h, P_batch.c
        functions.save(staging)
        (staging / MODEL_JSON).write_text(json.dumps(model_description(functions, trim, lin), indent=2) + "\n")
        points = 0
        if verify:
            # The library is compiled under WARNING_FLAGS (at host_optimization(), -O3 by default,
            # which only adds warnings), so this compile is the strict check as well; it is
            # content-addressed (c_runtime), so a build of C that was verified before compiles
            # nothing.
            cmodel = CModel(
                source_path,
                options.prefix,
                options.real,
                functions.model.nx,
                functions.model.nu,
                n_params=len(functions.model.parameters),
                n_error=len(error_states(functions.model)),
                prefetch_simd=True,  # verify_c batches: its vector kernel compiles beside the plant
            )
            points = verify_c(cmodel, functions, trim, dt=verify_dt(lin, options.substeps))
        else:
            compile_check(source_path)
            compile_check(staging / sources.batch_source_name)
            compile_check(staging / sources.simd_source_name, extra=simd_flags(options.prefix))
        written = sorted(p.name for p in staging.iterdir())
        (staging / MANIFEST).write_text(manifest_text(staging, written))
        files = tuple(sorted([*written, MANIFEST]))
        _replace_folder(staging, out_dir)
    except OSError as exc:
        shutil.rmtree(staging, ignore_errors=True)
        raise QuadgenError(f"output folder {out_dir}: {exc.strerror or exc}") from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return BuildResult(out_dir, files, trim, lin, functions, points)


def _replace_folder(new: Path, target: Path) -> None:
    """Move ``new`` into place at ``target``; an existing ``target`` is swapped out, then removed.

    ``target`` is checked again just before the swap (:func:`check_build_folder`), so a file a
    user put there while the build ran is not removed either.
    """
    os.chmod(new, 0o755)
    check_build_folder(target)
    if not target.exists():
        os.rename(new, target)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
    os.rmdir(old)
    os.rename(target, old)
    try:
        os.rename(new, target)
    except OSError:
        os.rename(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)


def summary(result: BuildResult) -> str:
    """The short text ``quadgen build`` prints."""
    p = result.functions.model.params
    options = codegen_options(p)
    t = result.trim
    no_hover = result.no_hover
    lines = [
        f"quadgen build: {p.source} (sha256 {p.sha256[:12]})",
        f"  configuration: {p.options.text()}; C prefix {options.prefix}, {options.real}, {options.substeps} RK4 sub-step(s)",
    ]
    if no_hover is None:
        eig = ", ".join(
            f"{e.real:.6g}{e.imag:+.3g}j" if e.imag else f"{e.real:.6g}" for e in np.unique(result.linear.eigenvalues)
        )
        speeds = span_text([r.speed for r in t.rotors], ".6g")
        lines += [
            f"  hover: rotor speed{'s' if ' to ' in speeds else ''} {speeds} rad/s "
            f"({span_text([r.speed_rpm for r in t.rotors], '.6g')} rpm), "
            f"{span_text([r.voltage for r in t.rotors], '.4g')} V per motor; inputs "
            + ", ".join(f"{n}={v:.6g}" for n, v in zip(t.input_names, t.u)),
            f"  thrust-to-weight at V_nom {t.thrust_to_weight:.4g}; trim residual {t.residual:.2g}",
            f"  eigenvalues of A (distinct): {eig}; controllability rank {result.linear.controllability_rank}",
        ]
    else:
        lines += [
            f"  no hover trim: {no_hover}; thrust-to-weight at V_nom {t.thrust_to_weight:.4g}",
            "  built without trim point and A, B; verified around the equilibrium beyond the limits",
        ]
    lines += [
        f"  wrote {result.out_dir}: " + ", ".join(result.files),
        f"  C compiled under {' '.join(WARNING_FLAGS)}; every function (dynamics, step, jacobian, state_error, "
        f"simulate and the _p forms) verified against CasADi at {result.verified_points} points, "
        f"and the batches (simulate_batch, simulate_feedback, simulate_batch_soa, step_batch_soa) at {VERIFY_VEHICLES} vehicles",
    ]
    return "\n".join(lines)


def span_text(values, spec: str) -> str:
    """One value where the rotors share it (to the printed digits of ``spec``), else "least to
    largest": the rotors of an airframe whose centre of mass is nearer some of them hover at
    different speeds, rotors with their own propellers have their own top speeds."""
    lo, hi = format(min(values), spec), format(max(values), spec)
    return lo if lo == hi else f"{lo} to {hi}"
