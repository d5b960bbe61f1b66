"""Input modes: what drives the model, as one object per mode (docs/conventions.md, "Input modes").

Each mode owns everything it means:

* its signals: the inputs, and the states it adds after the rigid body's (12, or 13 in the
  quaternion form);
* the rotor speeds and the wrench [T, tau_x, tau_y, tau_z] it gives the rigid body, and the
  equations of its own states;
* its validation of a parameter set (called by the loader, :mod:`quadgen.model.parameters`);
* its actuator limits, its inputs for a requested total thrust, and its states in steady
  state at a rotor speed (the hover guess of the trim, the studies' thrust schedules).

A new mode (like the rotor-speed command with a first-order lag, :class:`SpeedCommandMode`) is
one more subclass of :class:`InputMode` registered in :data:`INPUT_MODES`; the loader, the
model, the trim, the build and the studies use it through this interface only.

The module is light: SymPy is imported by the methods that build equations, NumPy by the one
that samples, so that the parameter loader can import it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import ClassVar

from quadgen.model import motor
from quadgen.model.errors import ParameterError, QuadgenError
from quadgen.model.signals import Signal, SignalKind

PAPER_ROTORS = 4  # the paper's vehicle, and the number of rotors of the shorthand frames


@dataclass(frozen=True)
class ActuatorLimits:
    """Box limits of the inputs, in the inputs' order and units (rad/s or V)."""

    u_min: tuple[float, ...]
    u_max: tuple[float, ...]


@dataclass(frozen=True)
class InputMode:
    """Base class of the input modes; a mode is a frozen dataclass of its options and of the
    number of rotors ``n_rotors`` it drives (keyword only; 4 for the paper's vehicle).

    Class attributes
    ----------------
    name : str
        The value of ``[model] inputs`` that selects the mode.
    has_input_stage : bool
        Whether the wrench depends on the inputs only (then the C evaluates the mixer once per
        step, outside the RK4 stages); False where it depends on states (rotor speeds).
    motor_in_model : bool
        Whether the motor's voltage and current are the model's own signals; otherwise the
        trim reports the motor's steady state at the rotor speed.
    rotor_drive : str
        What drives rotor i, for headers: ``"input Omega_i"``, ``"input V_i"``, ...
    needs_full_rank : bool
        Whether the mode needs a fully actuated airframe (effectiveness rank 6).
    """

    name: ClassVar[str]
    rotor_drive: ClassVar[str]
    has_input_stage: ClassVar[bool] = True
    motor_in_model: ClassVar[bool] = False
    needs_full_rank: ClassVar[bool] = False
    n_rotors: int = field(default=PAPER_ROTORS, kw_only=True)

    # --- options ---------------------------------------------------------------------------
    @classmethod
    def from_options(cls, options) -> InputMode:
        """The mode of a ``[model]`` table (:class:`~quadgen.model.parameters.ModelOptions`)."""
        return cls(n_rotors=options.n_rotors)

    @property
    def rotor_numbers(self) -> range:
        """1..N, the rotors' numbers."""
        return range(1, self.n_rotors + 1)

    def options(self) -> dict:
        """The ``Parameters.replace`` keywords that select this mode with its options."""
        return {"inputs": self.name, "inductance": False}

    def option_items(self) -> tuple[tuple[str, str], ...]:
        """``(key, value)`` of the mode's options after ``frame`` in the configuration text."""
        return ()

    def without_motor(self) -> InputMode:
        """The mode that sets the rotors' thrust directly, without the motor's lag (itself here)."""
        return self

    def with_box_limits(self) -> InputMode:
        """The mode whose inputs are actuator commands with box limits (itself here)."""
        return self

    # --- signals ---------------------------------------------------------------------------
    def inputs(self) -> tuple[Signal, ...]:
        """The input vector u, in order."""
        raise NotImplementedError(f"{type(self).__name__} must declare its inputs")

    def states(self) -> tuple[Signal, ...]:
        """The states the mode adds after the rigid body's, in order (none here)."""
        return ()

    # --- validation ------------------------------------------------------------------------
    def validate(self, params) -> None:
        """Raise :class:`ParameterError` if ``params`` cannot be used with this mode.

        The rules follow from the mode's signals: ``inductance = true`` needs a mode with that
        option, winding-current states need L > 0, rotor-speed states need J_rot > 0.
        """
        from quadgen.model.parameters import toml_literal

        o, v, source = params.options, params.values, params.source
        if o.inductance and not self.options()["inductance"]:  # the mode does not model the winding
            raise ParameterError(
                source,
                "model.inductance",
                o.inductance,
                f'the winding inductance is modelled only with model.inputs = "voltage" (the winding '
                f"currents are then states), but model.inputs is {toml_literal(o.inputs)}; "
                f'set inputs = "voltage" or inductance = false',
            )
        kinds = {s.kind for s in self.states()}
        if SignalKind.CURRENT in kinds and v["L"] <= 0:
            raise ParameterError(
                source,
                "motor.L",
                v["L"],
                'must be > 0 [H] when the inductance is modelled (inputs = "voltage", inductance = true): '
                "L di/dt = V - R i - Ke Omega needs an inductance; set inductance = false to neglect it",
            )
        # Where the motor is in the model J_rot dOmega/dt is its torque balance; with the speed
        # lag the default tau is J_rot over the motor's damping (tau = 0 for J_rot = 0), while a
        # given tau needs no inertia (then there are no gyroscopic and spin-up terms).
        needs_inertia = self.motor_in_model or "tau" in params.computed
        if SignalKind.ROTOR_SPEED in kinds and min(c.J_rot for c in params.rotor_coefficients) <= 0 and needs_inertia:
            why = (
                "a rotor whose speed changes needs a rotating inertia (J_rot dOmega/dt is its torque balance)"
                if self.motor_in_model
                else "the default [motor] tau is J_rot over the motor's damping, 0 here; give tau to fly without it"
            )
            raise ParameterError(
                source,
                "motor.Jr",
                v["Jr"],
                f"J_rot = motor.Jr + propeller.J = {params.J_rot:g} [kg*m^2] must be > 0 with model.inputs = "
                f"{toml_literal(o.inputs)}: the rotor speeds are states, and {why}; "
                f"J_rot = 0 is valid with speed or wrench inputs",
            )

    # --- equations (SymPy) -----------------------------------------------------------------
    def rotor_speeds(self, airframe) -> tuple:
        """Omega_i [rad/s] as expressions of the model's states and inputs; ``airframe`` is the
        :class:`quadgen.model.quadrotor.AirframeModel` of the derivation."""
        raise NotImplementedError(f"{type(self).__name__} must say where the rotor speeds come from")

    def wrench(self, airframe, speeds):
        """The wrench on the body from the rotor speeds: [T, tau_x, tau_y, tau_z] [N, N m] =
        M Omega^2 (eq. 7) for rotors along z_B, else [F; tau] = W Omega^2 (6 rows)."""
        import sympy as sp

        return airframe.wrench_rows * sp.Matrix([w**2 for w in speeds])

    def state_equations(self, speeds, sym: dict, airframe) -> list:
        """d/dt of :meth:`states`, in order; ``sym`` maps parameter names to symbols and
        ``airframe`` holds each rotor's coefficients (:class:`quadgen.model.rotors.Rotor`)."""
        return []

    def command_stage(self) -> tuple[Signal, ...]:
        """The input stage of a mode without one (``has_input_stage`` False: its wrench depends on
        states) whose state equations take a function of the inputs alone: the signals of that
        function, computed once per step instead of in every RK4 stage.  Empty by default; the
        motor commands' commanded speeds (:class:`MotorCommandMode`).  A mode with one gives its
        expressions (:meth:`command_stage_exprs`) and its state equations in the stage's symbols
        (:meth:`staged_state_equations`)."""
        return ()

    def command_stage_exprs(self, sym: dict) -> list:
        """The values of :meth:`command_stage` as SymPy expressions of the inputs and parameters."""
        raise NotImplementedError(f"{type(self).__name__} has no command stage")

    def staged_state_equations(self, stage_symbols, speeds, sym: dict, airframe) -> list:
        """:meth:`state_equations` with the command stage's values as the symbols ``stage_symbols``."""
        raise NotImplementedError(f"{type(self).__name__} has no command stage")

    # --- operating points ------------------------------------------------------------------
    def top_speed(self, params, rotor: int) -> float:
        """The largest steady speed [rad/s] rotor ``rotor`` reaches: its motor's at V_nom
        (:func:`motor.steady_speed`), the trim's max_speed and max_thrust."""
        return motor.steady_speed(params, params["V_nom"], rotor)

    def actuator_limits(self, params) -> ActuatorLimits | None:
        """Box limits of the inputs, or None where the mode has none (see the subclass)."""
        return None

    def thrust_to_input(self, params, thrust: float) -> tuple[float, ...]:
        """The inputs that hold a total thrust [N] upwards, level, with no moment: the rotors at
        equal speeds where those balance, else split as the hover trim splits the weight
        (:func:`motor.speeds_for_thrust`).

        Raises
        ------
        QuadgenError
            For a negative thrust.
        """
        if thrust < 0:
            raise QuadgenError(f"thrust {thrust} N: must be >= 0")
        per_rotor = any(s.rotor for s in self.inputs())  # the wrench modes' allocation balances it itself
        return self._inputs_for_thrust(params, thrust, motor.speeds_for_thrust(params, thrust) if per_rotor else ())

    def _inputs_for_thrust(self, params, thrust: float, speeds: tuple[float, ...]) -> tuple[float, ...]:
        """The inputs of ``thrust`` [N] whose rotor speeds are ``speeds`` [rad/s] (the per-rotor
        modes: :meth:`inputs_for_speeds`; the wrench modes give the thrust itself)."""
        return self.inputs_for_speeds(params, speeds)

    def inputs_for_speeds(self, params, speeds) -> tuple[float, ...]:
        """The inputs that hold the rotors at ``speeds`` [rad/s] in steady state.

        Raises
        ------
        QuadgenError
            Where the mode's inputs are not per-rotor commands (wrench).
        """
        raise QuadgenError(f"{self.name} inputs are not per-rotor commands; fly them as rotor speeds")

    def steady_states(self, params, speed: float) -> tuple[float, ...]:
        """Values of :meth:`states` with every rotor steady at ``speed`` [rad/s] (the hover guess).

        Rotor speeds are ``speed``; winding currents hold it against the propeller,
        Kt i = d Omega^2 (:func:`quadgen.model.motor.steady_state`).
        """
        out = []
        for s in self.states():
            if s.kind is SignalKind.ROTOR_SPEED:
                out.append(speed)
            elif s.kind is SignalKind.CURRENT:
                out.append(motor.steady_state(params, speed, s.rotor)[1])
            else:
                raise TypeError(
                    f"{type(self).__name__}: no steady value for a state of kind {s.kind.value}; override steady_states"
                )
        return tuple(out)

    def rotor_electrics(self, model, x, u, rotor: int, speed: float) -> tuple[float, float]:
        """(V [V], i [A]) of the motor of ``rotor`` at the point (x, u), rotor at ``speed`` [rad/s].

        Here the motor is not in the model: its steady state at that speed.
        """
        return motor.steady_state(model.params, speed, rotor)

    def singular_trim_reason(self, params) -> str | None:
        """Why the trim's equations may have no finite Jacobian, for its error message (None)."""
        return None

    def realisable_inputs(self, model, us, hover_speed: float, rng):
        """Inputs near hover the actuators can produce, for verification (``us`` as drawn)."""
        return us

    def negative_input_effect(self) -> str | None:
        """What a negative input does to this model, for the reports of a controller that asked
        for one (a rotor speed: thrust b Omega^2 stays positive); None where negative inputs are
        ordinary (moments)."""
        return "a negative rotor speed still gives positive thrust b Omega^2, so the linear law loses its sign"


@dataclass(frozen=True)
class WrenchMode(InputMode):
    """Total thrust U1 [N] along z_B and body moments U2..U4 [N m] as inputs.

    The rotor speeds, needed by the gyroscopic term, come from the allocation Omega^2 = A U:
    for the paper's four rotors the inverted mixer M^-1 (symbolic in l, b, d); for a
    ``[[rotor]]`` airframe the minimum-norm solution A = W^T (W W^T)^-1 of its effectiveness
    rows, evaluated exactly at the file's geometry and held as the parameters ``alloc<i>_U<j>``.
    With more rotors than rows, A leaves out the null space of W: speed combinations that change
    no force or moment (docs/conventions.md "Airframes: any rotor set").  On a fully actuated
    airframe (tilted rotors, rank 6) U holds no in-plane force: A is the allocation of the 6-D
    wrench with F_x = F_y = 0 (the 6-D wrench is :class:`BodyWrenchMode`).

    There are no box limits: the wrenches the rotors can give are the image of the speed box
    [0, Omega_max]^N under the mixer, a polytope of coupled thrust and moments, not a box
    (:meth:`actuator_limits` is None).  Fly it as rotor speeds (:meth:`with_box_limits`).
    """

    name: ClassVar[str] = "wrench"
    rotor_drive: ClassVar[str] = "the allocation, from U1..U4"

    def inputs(self) -> tuple[Signal, ...]:
        return (
            Signal("U1", "N", "total thrust along z_B", SignalKind.THRUST, axis="z"),
            Signal("U2", "N*m", "roll moment about x_B", SignalKind.MOMENT, axis="x"),
            Signal("U3", "N*m", "pitch moment about y_B", SignalKind.MOMENT, axis="y"),
            Signal("U4", "N*m", "yaw moment about z_B", SignalKind.MOMENT, axis="z"),
        )

    def with_box_limits(self) -> InputMode:
        return SpeedMode(n_rotors=self.n_rotors)

    def validate(self, params) -> None:
        """The rotors must set the wrench the inputs name: rank 4 of (F_z, M) for rotors along
        z_B, rank 6 for tilted rotors (else the allocation would give a different wrench)."""
        super().validate(params)
        from quadgen.model import airframe

        geometry = params.geometry
        matrix = params.effectiveness()[airframe.controllable_rows(geometry)]
        rank = airframe.effectiveness_rank(matrix)
        needed = 6 if self.needs_full_rank else matrix.shape[0]
        if rank < needed or (self.needs_full_rank and matrix.shape[0] < 6):
            what = (
                "a fully actuated airframe (tilted rotors, effectiveness rank 6)"
                if self.needs_full_rank
                else "rotors that set thrust and the moments independently"
            )
            raise ParameterError(
                params.source,
                "model.inputs",
                self.name,
                f"needs {what}; these {len(geometry)} rotors have rank {rank} of {matrix.shape[0]} "
                "controlled rows: use speed inputs",
            )
        import numpy as np

        # The allocation of the level hover's wrench (the weight along z_B) must need no negative
        # thrust: quadgen's rotors do not reverse (thrust b Omega^2 >= 0).
        full = params.effectiveness()
        rows = full if self.needs_full_rank or not airframe.is_axial(geometry) else full[2:6]
        weight = np.zeros(rows.shape[0])
        weight[2 if rows.shape[0] == 6 else 0] = params["m"] * params["g"]
        thrusts = np.linalg.pinv(rows) @ weight
        negative = [g.index for g, t in zip(geometry, thrusts) if t < -1e-9 * np.max(np.abs(thrusts))]
        if negative:
            raise ParameterError(
                params.source,
                "model.inputs",
                self.name,
                f"the minimum-norm allocation of the hover's weight needs negative thrust on rotor "
                f"{', '.join(map(str, negative))}, and rotors here do not reverse: use speed inputs",
            )

    def rotor_speeds(self, airframe) -> tuple:
        import sympy as sp

        squares = airframe.allocation(self.inputs()) * sp.Matrix([s.symbol for s in self.inputs()])
        return tuple(sp.sqrt(q) for q in squares)

    def wrench(self, airframe, speeds):
        """The inputs themselves: [U1, U2, U3, U4], or [0, 0, U1, U2, U3, U4] on tilted rotors."""
        import sympy as sp

        u = [s.symbol for s in self.inputs()]
        return sp.Matrix(u if airframe.axial else [0, 0, *u])

    def _inputs_for_thrust(self, params, thrust, speeds):
        return tuple(thrust if s.kind is SignalKind.THRUST else 0.0 for s in self.inputs())

    def negative_input_effect(self) -> str | None:
        return None  # negative moments are ordinary; a negative thrust is refused by the allocation

    def realisable_inputs(self, model, us, hover_speed, rng):
        """The wrench of rotor speeds within +-30 % of hover (any wrench would give NaN speeds),
        drawn again where the allocation's minimum-norm speeds of it are not all real."""
        import numpy as np

        values = {**model.airframe.values(), **model.parameter_values}
        wrench = np.array(model.airframe.wrench_rows.xreplace(values), dtype=float)
        allocation = np.array(model.airframe.allocation(self.inputs()).xreplace(values), dtype=float)
        rows = slice(None) if model.airframe.axial or len(self.inputs()) == 6 else slice(2, 6)
        out = np.empty((us.shape[0], len(self.inputs())))
        for k in range(us.shape[0]):
            for _attempt in range(1000):
                w = wrench[rows] @ (hover_speed * rng.uniform(0.7, 1.3, self.n_rotors)) ** 2
                if np.all(allocation @ w >= 0):
                    break
            else:  # validate() has checked the hover; a null space this large is not expected
                raise QuadgenError(f"{self.name} inputs: no wrench near hover whose allocation has real rotor speeds")
            out[k] = w
        return out


@dataclass(frozen=True)
class BodyWrenchMode(WrenchMode):
    """Force F_x, F_y, F_z [N] and moment M_x, M_y, M_z [N m] in body axes as inputs: the 6-D
    wrench of a fully actuated airframe (tilted rotors, effectiveness rank 6).

    The rotor speeds come from the exact allocation Omega^2 = A [F; M], A = W^T (W W^T)^-1
    (:class:`WrenchMode`); the inputs act on the body as given.
    """

    name: ClassVar[str] = "body_wrench"
    rotor_drive: ClassVar[str] = "the allocation, from F_x..M_z"
    needs_full_rank: ClassVar[bool] = True

    def inputs(self) -> tuple[Signal, ...]:
        return (
            Signal("F_x", "N", "force along x_B", SignalKind.FORCE, axis="x"),
            Signal("F_y", "N", "force along y_B", SignalKind.FORCE, axis="y"),
            Signal("F_z", "N", "force along z_B", SignalKind.FORCE, axis="z"),
            Signal("M_x", "N*m", "moment about x_B", SignalKind.MOMENT, axis="x"),
            Signal("M_y", "N*m", "moment about y_B", SignalKind.MOMENT, axis="y"),
            Signal("M_z", "N*m", "moment about z_B", SignalKind.MOMENT, axis="z"),
        )

    def wrench(self, airframe, speeds):
        import sympy as sp

        return sp.Matrix([s.symbol for s in self.inputs()])

    def _inputs_for_thrust(self, params, thrust, speeds):
        return tuple(thrust if s.kind is SignalKind.FORCE and s.axis == "z" else 0.0 for s in self.inputs())


@dataclass(frozen=True)
class SpeedMode(InputMode):
    """Rotor speeds Omega_1..4 [rad/s] as inputs, limited to [0, Omega_max(V_nom)]."""

    name: ClassVar[str] = "speed"
    rotor_drive: ClassVar[str] = "input Omega_i"

    def inputs(self) -> tuple[Signal, ...]:
        return tuple(_speed_signal(i) for i in self.rotor_numbers)

    def rotor_speeds(self, airframe) -> tuple:
        return tuple(s.symbol for s in self.inputs())

    def actuator_limits(self, params) -> ActuatorLimits:
        """[0, Omega_max,i] [rad/s]: Omega_max,i the steady speed of rotor i at V_nom
        (:func:`motor.steady_speed`; one value unless rotors have their own propellers)."""
        top = tuple(motor.steady_speed(params, params["V_nom"], i) for i in self.rotor_numbers)
        return ActuatorLimits((0.0,) * self.n_rotors, top)

    def inputs_for_speeds(self, params, speeds) -> tuple[float, ...]:
        """The speeds themselves [rad/s]."""
        return tuple(float(w) for w in speeds)


@dataclass(frozen=True)
class VoltageMode(InputMode):
    """Motor voltages V_1..4 [V] as inputs; the rotor speeds [rad/s] join the state.

    With ``inductance`` the winding currents [A] are states too (L di/dt = V - R i - Ke Omega);
    without it i = (V - Ke Omega) / R.  Inputs are limited to [0, V_nom].
    """

    name: ClassVar[str] = "voltage"
    rotor_drive: ClassVar[str] = "input V_i"
    has_input_stage: ClassVar[bool] = False
    motor_in_model: ClassVar[bool] = True
    inductance: bool = False

    def options(self) -> dict:
        return {"inputs": self.name, "inductance": self.inductance}

    def option_items(self) -> tuple[tuple[str, str], ...]:
        return (("inductance", "true" if self.inductance else "false"),)

    @classmethod
    def from_options(cls, options) -> VoltageMode:
        return cls(inductance=options.inductance, n_rotors=options.n_rotors)

    def without_motor(self) -> InputMode:
        return SpeedMode(n_rotors=self.n_rotors)

    def inputs(self) -> tuple[Signal, ...]:
        return tuple(
            Signal(f"V_{i}", "V", f"voltage of motor {i}", SignalKind.VOLTAGE, rotor=i) for i in self.rotor_numbers
        )

    def states(self) -> tuple[Signal, ...]:
        speeds = tuple(_speed_signal(i) for i in self.rotor_numbers)
        if not self.inductance:
            return speeds
        return speeds + tuple(
            Signal(f"i_{i}", "A", f"winding current of motor {i}", SignalKind.CURRENT, rotor=i)
            for i in self.rotor_numbers
        )

    def _of_kind(self, kind: SignalKind) -> list:
        return [s.symbol for s in self.states() if s.kind is kind]

    def rotor_speeds(self, airframe) -> tuple:
        return tuple(self._of_kind(SignalKind.ROTOR_SPEED))

    def state_equations(self, speeds, sym: dict, airframe) -> list:
        """J_i dOmega_i/dt = Kt i_i - d_i Omega_i^2 (each rotor's own d and J), and with the
        inductance L di/dt = V - R i - Ke Omega."""
        volts = [s.symbol for s in self.inputs()]
        if self.inductance:
            currents = self._of_kind(SignalKind.CURRENT)
        else:
            currents = [motor.current_without_inductance(v, w, sym["R"], sym["Ke"]) for v, w in zip(volts, speeds)]
        rates = [
            motor.speed_rate(i, w, sym["Kt"], rotor.d, rotor.J)
            for i, w, rotor in zip(currents, speeds, airframe.rotors, strict=True)
        ]
        if self.inductance:
            rates += [
                motor.current_rate(v, i, w, sym["R"], sym["L"], sym["Ke"]) for v, i, w in zip(volts, currents, speeds)
            ]
        return rates

    def actuator_limits(self, params) -> ActuatorLimits:
        """[0, V_nom] [V]."""
        return ActuatorLimits((0.0,) * self.n_rotors, (params["V_nom"],) * self.n_rotors)

    def inputs_for_speeds(self, params, speeds) -> tuple[float, ...]:
        """The steady-state voltages [V] of the speeds: Kt i = d_i Omega_i^2, V = R i + Ke Omega."""
        return tuple(motor.steady_state(params, float(w), i)[0] for i, w in enumerate(speeds, start=1))

    def negative_input_effect(self) -> str | None:
        return (
            "a negative voltage drives the rotor into reverse, where this model, valid for Omega >= 0, has the "
            "drag torque d Omega^2 push it further, and the speed runs away"
        )

    def rotor_electrics(self, model, x, u, rotor, speed):
        """The input voltage, and the current state (with L) or (V - Ke Omega) / R."""
        p = model.params
        volts = float(u[model.input_index_of(SignalKind.VOLTAGE, rotor=rotor)])
        if self.inductance:
            return volts, float(x[model.state_index_of(SignalKind.CURRENT, rotor=rotor)])
        return volts, (volts - p["Ke"] * speed) / p["R"]


@dataclass(frozen=True)
class LaggedRotorMode(InputMode):
    """Base of the modes whose rotor speeds join the state and follow a commanded speed with a
    first-order lag: Omega_i_dot = (Omega_c,i - Omega_i) / tau, tau [s] the key ``[motor] tau``
    (by default the motor's own time constant at hover, :func:`quadgen.model.motor.time_constant`).
    A subclass says what its inputs are and which speed each commands (:meth:`commanded_speeds`).
    The motor is not in the model: the trim reports its steady state at the rotor speed."""

    has_input_stage: ClassVar[bool] = False

    def without_motor(self) -> InputMode:
        return SpeedMode(n_rotors=self.n_rotors)

    def states(self) -> tuple[Signal, ...]:
        return tuple(_speed_signal(i) for i in self.rotor_numbers)

    def rotor_speeds(self, airframe) -> tuple:
        return tuple(s.symbol for s in self.states())

    def commanded_speeds(self, sym: dict) -> list:
        """Omega_c,i [rad/s] of the inputs, SymPy expressions (``sym``: the parameters' symbols)."""
        raise NotImplementedError(f"{type(self).__name__} must say which speed its inputs command")

    def state_equations(self, speeds, sym: dict, airframe) -> list:
        """Omega_i_dot = (Omega_c,i - Omega_i) / tau (docs/conventions.md "Rotor-speed lag")."""
        return self.lag_equations(self.commanded_speeds(sym), speeds, sym)

    @staticmethod
    def lag_equations(commanded, speeds, sym: dict) -> list:
        """Omega_i_dot = (Omega_c,i - Omega_i) / tau [rad/s^2] of the commanded speeds ``commanded``
        (expressions, or the symbols of :meth:`command_stage`)."""
        return [(c - w) / sym["tau"] for c, w in zip(commanded, speeds, strict=True)]

    def command_stage_exprs(self, sym: dict) -> list:
        """The commanded speeds (:meth:`commanded_speeds`)."""
        return self.commanded_speeds(sym)

    def staged_state_equations(self, stage_symbols, speeds, sym: dict, airframe) -> list:
        """The lag of :meth:`state_equations` towards the stage's commanded speeds."""
        return self.lag_equations(stage_symbols, speeds, sym)


@dataclass(frozen=True)
class SpeedCommandMode(LaggedRotorMode):
    """Commanded rotor speeds Omega_c,1..4 [rad/s] as inputs, followed with the first-order lag
    of :class:`LaggedRotorMode`.  Inputs are limited to [0, Omega_max(V_nom)], the speeds the
    motor can hold (as with speed inputs).
    """

    name: ClassVar[str] = "speed_command"
    rotor_drive: ClassVar[str] = "input Omega_c_i through the lag tau"

    def inputs(self) -> tuple[Signal, ...]:
        return tuple(
            Signal(f"Omega_c_{i}", "rad/s", f"commanded speed of rotor {i}", SignalKind.COMMANDED_SPEED, rotor=i)
            for i in self.rotor_numbers
        )

    def commanded_speeds(self, sym: dict) -> list:
        """The inputs themselves."""
        return [s.symbol for s in self.inputs()]

    def actuator_limits(self, params) -> ActuatorLimits:
        """[0, Omega_max] [rad/s], as :meth:`SpeedMode.actuator_limits`."""
        return SpeedMode(n_rotors=self.n_rotors).actuator_limits(params)

    def inputs_for_speeds(self, params, speeds) -> tuple[float, ...]:
        """The speeds themselves [rad/s]: in steady state a rotor turns at its command."""
        return tuple(float(w) for w in speeds)


@dataclass(frozen=True)
class MotorCommandMode(LaggedRotorMode):
    """Normalised motor commands u_1..4 in [0, 1] as inputs (an ESC's command: a Crazyflie's
    PWM / 65535, PX4's ``actuator_motors`` after its mixer's THR_MDL_FAC curve), each setting its
    rotor's speed through PX4's thrust model and the first-order lag of :class:`LaggedRotorMode`:

        Omega_i_dot = (Omega_full sqrt(f u_i^2 + (1 - f) u_i) - Omega_i) / tau

    so that in steady state the thrust b Omega_i^2 is T_full (f u_i^2 + (1 - f) u_i), T_full =
    b Omega_full^2 the thrust at full command (PX4's ``CA_ROTOR<i>_CT``).  Omega_full [rad/s] is
    ``[motor] full_speed`` (by default Omega_max, the steady speed at V_nom), f the dimensionless
    ``[motor] thrust_model_factor`` in [0, 1] (PX4's ``THR_MDL_FAC``; 1 by default, a speed
    proportional to the command), tau ``[motor] tau`` (docs/conventions.md "Motor commands").
    The trim starts from the commands of its guessed speeds (:meth:`inputs_for_speeds`).
    """

    name: ClassVar[str] = "motor_command"
    rotor_drive: ClassVar[str] = "input u_i through f u^2 + (1 - f) u and the lag tau"

    def inputs(self) -> tuple[Signal, ...]:
        return tuple(
            Signal(f"u_{i}", "1", f"normalised command of motor {i}, in [0, 1]", SignalKind.MOTOR_COMMAND, rotor=i)
            for i in self.rotor_numbers
        )

    def commanded_speeds(self, sym: dict) -> list:
        """Omega_full sqrt(f u_i^2 + (1 - f) u_i): the steady speed of each command."""
        import sympy as sp

        factor, full = sym["thrust_model_factor"], sym["full_speed"]
        return [full * sp.sqrt(motor.normalized_thrust(s.symbol, factor)) for s in self.inputs()]

    def command_stage(self) -> tuple[Signal, ...]:
        """Omega_c,i [rad/s], :meth:`commanded_speeds` of the inputs: once per step, so that a
        step takes one square root per rotor, not one per rotor and RK4 stage."""
        return tuple(
            Signal(
                f"Omega_c_{i}",
                "rad/s",
                f"commanded speed of rotor {i}, Omega_full sqrt(f u_{i}^2 + (1 - f) u_{i})",
                SignalKind.COMMANDED_SPEED,
                rotor=i,
            )
            for i in self.rotor_numbers
        )

    def actuator_limits(self, params) -> ActuatorLimits:
        """[0, 1]: the normalised commands' range."""
        return ActuatorLimits((0.0,) * self.n_rotors, (1.0,) * self.n_rotors)

    def top_speed(self, params, rotor: int) -> float:
        """The motor's speed at V_nom, or Omega_full where a full command asks for less."""
        return min(super().top_speed(params, rotor), params["full_speed"])

    def inputs_for_speeds(self, params, speeds) -> tuple[float, ...]:
        """The commands whose steady speeds are ``speeds`` [rad/s] (:func:`motor.command_for_speed`)."""
        full, factor = params["full_speed"], params["thrust_model_factor"]
        return tuple(motor.command_for_speed(float(w), full, factor) for w in speeds)

    def singular_trim_reason(self, params) -> str | None:
        """A rotor at rest (command 0) in the trim, where the steady speed's slope is infinite for f < 1."""
        return (
            "a rotor at rest needs the command 0, where the steady speed Omega_full sqrt(f u^2 + (1 - f) u) has an "
            f"infinite slope (motor.thrust_model_factor = {params['thrust_model_factor']:g}); trim this airframe with "
            "speed_command inputs, whose steady state is the same at Omega_c = Omega_full sqrt(f u^2 + (1 - f) u)"
        )

    def negative_input_effect(self) -> str | None:
        return (
            "a negative motor command is outside [0, 1]: f u^2 + (1 - f) u is then negative for f < 1, its square "
            "root not real, and the step's result not finite"
        )


def _speed_signal(i: int) -> Signal:
    return Signal(f"Omega_{i}", "rad/s", f"speed of rotor {i}", SignalKind.ROTOR_SPEED, rotor=i)


@lru_cache(maxsize=16)
def inverse_mixer(mixer):
    """M^-1, each entry cancelled (the wrench mode's Omega_i^2 = M^-1 w), once per mixer (about 0.2 s)."""
    import sympy as sp

    return sp.ImmutableMatrix(mixer.inv().applyfunc(sp.cancel))


INPUT_MODES: dict[str, type[InputMode]] = {
    m.name: m for m in (WrenchMode, SpeedMode, VoltageMode, SpeedCommandMode, BodyWrenchMode, MotorCommandMode)
}


def input_mode(options) -> InputMode:
    """The :class:`InputMode` selected by a ``[model]`` table (``options.inputs``)."""
    return INPUT_MODES[options.inputs].from_options(options)
