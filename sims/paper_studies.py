"""The paper's four vertical studies (section IV), checked against the closed-form kinematics
(20)-(23), and the same studies with the BN12 motor in the loop.

The total thrust is split over the rotors with no moment: at equal speeds on the paper's vehicle
(and on every airframe whose rotors balance at equal speeds), else of least sum Omega_i^4, as the
hover trim splits the weight (:func:`quadgen.model.motor.speeds_for_thrust`: the hframe's rear
rotors carry more).  The ideal studies run the configured
model with rotor-speed (or wrench) inputs, integrated by CVODES with switches hit exactly;
with the motor in the loop the inputs are the voltages that hold each thrust in steady state,
and a study needing more than V_nom is also run saturated at V_nom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quadgen.codegen.functions import build_functions
from quadgen.model import paper_equations as paper
from quadgen.model.input_modes import VoltageMode
from quadgen.model.kinematics import ThrustPulse, VerticalMotion
from quadgen.model.motor import speeds_for_thrust, steady_state
from quadgen.model.parameters import Parameters, load_parameters
from quadgen.model.quadrotor import build_model
from quadgen.model.signals import SignalKind
from quadgen.sims import figures_io
from quadgen.sims.simulate import Segment, SimulationResult, simulate, thrust_schedule
from quadgen.sims.study_configs import PaperStudiesConfig


@dataclass(frozen=True)
class Study:
    """One study of section IV: thrust pulses [N] over [t_start, t_end) [s], run to ``t_end``."""

    key: str
    name: str
    pulses: tuple[ThrustPulse, ...]
    t_end: float
    kind: str = "position"  # "position": z against (23); "velocity": z_dot and z_ddot against (20)


STUDIES = (
    Study("10N", "10 N for 1 s", (ThrustPulse(0.0, 1.0, 10.0),), 4.0),
    Study("19.8N", "19.8 N for 2 s, to 16 s", (ThrustPulse(0.0, 2.0, 19.8),), 16.0),
    Study(
        "19.8N-velocity",
        "velocity and acceleration of the 19.8 N study",
        (ThrustPulse(0.0, 2.0, 19.8),),
        16.0,
        kind="velocity",
    ),
    Study(
        "15N-twice",
        "15 N for 1 s, and again at 3 s for 1 s",
        (ThrustPulse(0.0, 1.0, 15.0), ThrustPulse(3.0, 4.0, 15.0)),
        10.0,
    ),
)


@dataclass(frozen=True)
class MotorRun:
    """A study with voltage inputs: at the requested voltage, and saturated at V_nom if needed."""

    needed_voltage: float  # [V] largest steady-state voltage the study asks of a motor
    feasible: bool
    requested: SimulationResult
    saturated: SimulationResult | None
    # why a study beyond V_nom was not flown saturated, or None
    saturated_not_flown: str | None = None


@dataclass(frozen=True)
class StudyResult:
    study: Study
    t_end: float
    run: SimulationResult
    z_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    accel: np.ndarray  # z_ddot of the model at each sample [m/s^2]
    apex: float
    t_apex: float
    motor: MotorRun | None
    figures: list[str] = field(default_factory=list)

    @property
    def z_end(self) -> float:
        return float(self.run.state("z")[-1])

    @property
    def v_end(self) -> float:
        return float(self.run.state("z_dot")[-1])

    @property
    def max_error(self) -> float:
        """max |z - z_ref| [m] for position studies, max |z_dot - v_ref| [m/s] for the velocity study."""
        if self.study.kind == "velocity":
            return float(np.max(np.abs(self.run.state("z_dot") - self.v_ref)))
        return float(np.max(np.abs(self.run.state("z") - self.z_ref)))

    @property
    def max_acceleration_error(self) -> float:
        return float(np.max(np.abs(self.accel - self.a_ref)))

    def as_dict(self) -> dict:
        out = {
            "name": self.study.name,
            "key": self.study.key,
            "thrust": [[p.t_start, p.t_end, p.thrust] for p in self.study.pulses],
            "t_end": self.t_end,
            "z_end": self.z_end,
            "v_end": self.v_end,
            "apex": self.apex,
            "t_apex": self.t_apex,
            "max_error": self.max_error,
            "max_error_unit": "m/s" if self.study.kind == "velocity" else "m",
            "max_acceleration_error": self.max_acceleration_error,
            "figures": list(self.figures),
        }
        if self.motor is not None:
            out.update(
                needed_voltage=self.motor.needed_voltage,
                feasible=self.motor.feasible,
                motor_z_end=float(self.motor.requested.state("z")[-1]),
                motor_saturated_z_end=(
                    None if self.motor.saturated is None else float(self.motor.saturated.state("z")[-1])
                ),
                motor_saturated_not_flown=self.motor.saturated_not_flown,
            )
        return out


@dataclass(frozen=True)
class PaperStudiesResult:
    config: PaperStudiesConfig
    studies: tuple[StudyResult, ...]

    def as_dict(self) -> dict:
        return {
            "studies": [s.as_dict() for s in self.studies],
            "paper": {"apex_about_m": paper.SECTION4_APEX.value, "z16_m": paper.SECTION4_Z_END.value},
        }


def _ideal_params(params: Parameters) -> Parameters:
    """The studies prescribe thrust: speed inputs unless the file asks for a wrench."""
    return params.replace(**params.options.mode.without_motor().options())


def needed_voltage(params: Parameters, pulses) -> float:
    """Largest steady-state motor voltage [V] the pulses ask for of any rotor (the thrust split as
    :func:`quadgen.model.motor.speeds_for_thrust` splits it)."""
    return max(
        steady_state(params, speed, rotor)[0]
        for p in pulses
        for rotor, speed in enumerate(speeds_for_thrust(params, p.thrust), start=1)
    )


def run(config: PaperStudiesConfig, progress=lambda msg: None) -> PaperStudiesResult:
    """Run every study (and its motor-in-the-loop twin); see the module docstring.

    The file's ``[aero]`` terms are left out: the closed forms (20)-(23) are those of the
    vertical motion in still air without drag."""
    params = config.params.without_aero()
    ideal = build_functions(build_model(_ideal_params(params)))
    motor_fns = None
    if config.motor_in_the_loop:
        motor_fns = build_functions(build_model(params.replace(**VoltageMode(params.options.inductance).options())))
    results = []
    for k, study in enumerate(STUDIES, start=1):
        progress(f"paper study {k}/{len(STUDIES)}: {study.name}")
        t_end = study.t_end if config.max_t_end is None else min(study.t_end, config.max_t_end)
        schedule = thrust_schedule(ideal, _within(study.pulses, t_end), t_end)
        x0 = ideal.model.with_attitude(np.zeros(ideal.model.nx), 0.0, 0.0, 0.0)  # level at rest at the origin
        sim = simulate(ideal, x0, schedule, t_end, dt=config.dt, rtol=config.rtol, atol=config.atol)
        ref = VerticalMotion(study.pulses, m=params["m"], g=params["g"])
        z_ref, v_ref, a_ref = ref.state(sim.t, t_end)
        iz = ideal.model.state_index_of(SignalKind.VELOCITY, axis="z")
        accel = np.array([float(ideal.dynamics(x, u)[iz]) for x, u in zip(sim.x, sim.u)])
        t_apex, apex = ref.apex(t_end)
        motor = _motor_run(motor_fns, params, study, t_end, config) if motor_fns is not None else None
        results.append(StudyResult(study, t_end, sim, z_ref, v_ref, a_ref, accel, apex, t_apex, motor))
    return PaperStudiesResult(config, tuple(results))


def _within(pulses, t_end: float) -> tuple:
    """The pulses that act before ``t_end`` [s] (a horizon shortened by ``max_t_end`` drops the
    later ones, which thrust_schedule refuses as never acting)."""
    return tuple(p for p in pulses if p.t_start < t_end)


def _motor_run(fns, params: Parameters, study: Study, t_end: float, config: PaperStudiesConfig) -> MotorRun:
    volts_needed = needed_voltage(params, study.pulses)
    feasible = volts_needed <= params["V_nom"]
    # Start spun down, at rest: the motor has to spin up, which the ideal study ignores.
    x0 = fns.model.with_attitude(np.zeros(fns.model.nx), 0.0, 0.0, 0.0)
    requested = thrust_schedule(fns, _within(study.pulses, t_end), t_end)
    sim = simulate(fns, x0, requested, t_end, dt=config.dt, rtol=1e-10, atol=1e-10)
    saturated, not_flown = None, None
    if not feasible and any(len(set(s.u)) > 1 for s in requested):
        # rotors that carry unequal shares (the hframe's): clipped at V_nom they no longer balance,
        # and the vehicle flips instead of climbing less
        not_flown = (
            "not flown saturated: the rotors carry unequal shares, so clipping each motor at V_nom would "
            "unbalance the moments and flip the vehicle"
        )
    elif not feasible:
        clipped = [Segment(s.t_start, tuple(min(v, params["V_nom"]) for v in s.u)) for s in requested]
        saturated = simulate(fns, x0, clipped, t_end, dt=config.dt, rtol=1e-10, atol=1e-10)
    return MotorRun(volts_needed, feasible, sim, saturated, not_flown)


MOTOR_KEYS = ("V_nom", "rated_speed", "no_load_speed", "R", "L", "Ke", "Kt", "Jr")


def motor_name(params) -> str:
    """The motor's name in the table and the legend: "the BN12" where the file's motor is the
    paper's (Table III, every [motor] value), else "the file's motor" (a user's own motor is not
    the BN12)."""
    paper = load_parameters()
    same = all(math.isclose(params[k], paper[k], rel_tol=1e-12) for k in MOTOR_KEYS)
    return "the BN12" if same else "the file's motor"


# ------------------------------------------------------------------------------------------------
def summary_table(result: PaperStudiesResult) -> str:
    """The table of every study, then the paper's own figures beside ours."""
    lines = [
        f"{'study':<48}{'apex m':>10}{'t_apex s':>10}{'z_end m':>13}{'v_end m/s':>11}{'max |err|':>12}"
        + (f"  {motor_name(result.config.params)} at V_nom" if result.config.motor_in_the_loop else "")
    ]
    if result.config.params.aero:
        lines.insert(0, "(the file's [aero] terms are left out: the closed forms (20)-(23) are those of still air)")
    for s in result.studies:
        unit = "m/s" if s.study.kind == "velocity" else "m"
        row = (
            f"{s.study.name:<48}{s.apex:>10.4f}{s.t_apex:>10.4f}{s.z_end:>13.6f}{s.v_end:>11.4f}"
            f"{s.max_error:>9.2e} {unit:<3}"
        )
        if s.motor is not None:
            verdict = "feasible" if s.motor.feasible else "INFEASIBLE"
            row += f"  needs {s.motor.needed_voltage:.3f} V: {verdict}"
        lines.append(row)
    by_key = {s.study.key: s for s in result.studies}
    main = by_key.get("19.8N")
    if main is not None and main.t_end == 16.0:
        lines.append("")
        lines.append(
            f"paper, section IV (19.8 N for 2 s): apex about {paper.SECTION4_APEX.text} m -> here "
            f"{main.apex:.3f} m at {main.t_apex:.3f} s; z(16 s) = {paper.SECTION4_Z_END.text} m -> here "
            f"{main.z_end:.6f} m (closed form {float(main.z_ref[-1]):.6f} m)"
        )
    if result.config.motor_in_the_loop:
        p = result.config.params
        bad = [s for s in result.studies if s.motor and not s.motor.feasible]
        lines.append(
            f"motor in the loop: {len(bad)} of {len(result.studies)} studies need more than "
            f"V_nom = {p['V_nom']:g} V"
            + (": " + "; ".join(f"{s.study.name} needs {s.motor.needed_voltage:.3f} V" for s in bad) if bad else "")
        )
        not_flown = next((s.motor.saturated_not_flown for s in bad if s.motor.saturated_not_flown), None)
        if not_flown:
            lines.append(f"  {not_flown}")
    return "\n".join(lines)


def plot(result: PaperStudiesResult, folder) -> list[str]:
    """Write the figures (like the paper's Fig. 4 and Fig. 5), record each study's paths in
    ``StudyResult.figures`` and return every path written.

    Studies with the same thrust pulses share one motor-in-the-loop figure."""
    motor_figures: dict = {}
    for s in result.studies:
        t = s.run.t
        if s.study.kind == "velocity":
            fig, ax = figures_io.new_figure(3, title=f"Fig. 5 (c): {s.study.name}")
            ax[0][0].plot(t, s.run.state("z_dot"), label="simulation (CVODES)")
            ax[0][0].plot(t, s.v_ref, "--", label="theory, eq. (20)")
            figures_io.label(ax[0][0], "time [s]", "velocity z_dot [m/s]")
            ax[1][0].plot(t, s.accel, label="model z_ddot")
            ax[1][0].plot(t, s.a_ref, "--", label="theory, T/m - g")
            figures_io.label(ax[1][0], "time [s]", "acceleration [m/s^2]")
            ax[2][0].plot(t, s.run.state("z_dot") - s.v_ref, label="velocity error")
            figures_io.label(ax[2][0], "time [s]", "error [m/s]", "simulation - theory")
            name = f"fig5_{s.study.key}"
        else:
            fig, ax = figures_io.new_figure(2, title=f"Fig. 4: {s.study.name}")
            ax[0][0].plot(t, s.run.state("z"), label="simulation (CVODES)")
            ax[0][0].plot(t, s.z_ref, "--", label="theory, eqs. (20)-(23)")
            ax[0][0].plot([s.t_apex], [s.apex], "o", label=f"apex {s.apex:.2f} m at {s.t_apex:.2f} s")
            figures_io.label(ax[0][0], "time [s]", "altitude z [m]")
            ax[1][0].plot(t, s.run.state("z") - s.z_ref, label="position error")
            figures_io.label(ax[1][0], "time [s]", "error [m]", "simulation - theory")
            name = f"fig4_{s.study.key}"
        s.figures.append(figures_io.save(fig, folder, name))
        if s.motor is not None:
            if s.study.pulses not in motor_figures:
                motor_figures[s.study.pulses] = _plot_motor(s, folder, motor_name(result.config.params))
            s.figures.append(motor_figures[s.study.pulses])
    return list(dict.fromkeys(f for s in result.studies for f in s.figures))


def _plot_motor(s: StudyResult, folder, motor: str) -> str:
    m = s.motor
    cols = 2 if m.saturated is not None else 1
    fig, ax = figures_io.new_figure(
        2,
        cols,
        width=6.0 * cols,
        title=f"Motor in the loop: {s.study.name} (needs {m.needed_voltage:.2f} V, "
        f"{'feasible' if m.feasible else 'infeasible'})",
    )
    runs = [("at the requested voltage", m.requested)] + ([("saturated at V_nom", m.saturated)] if m.saturated else [])
    for col, (title, run_) in enumerate(runs):
        ax[0][col].plot(s.run.t, s.z_ref, "--", label="ideal thrust, eq. (23)")
        ax[0][col].plot(run_.t, run_.state("z"), label=f"{motor} (motor model)")
        figures_io.label(ax[0][col], "time [s]", "altitude z [m]", title)
        ax[1][col].plot(run_.t, run_.input("V_1"), label="voltage V_1 [V]")
        ax[1][col].plot(run_.t, run_.state("Omega_1") / 50.0, label="rotor speed / 50 [rad/s]")
        figures_io.label(ax[1][col], "time [s]", "V [V], Omega/50 [rad/s]")
    return figures_io.save(fig, folder, f"motor_{s.study.key}")
