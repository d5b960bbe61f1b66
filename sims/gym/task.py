"""The tasks: hover at the trim, or fly to a waypoint; their options, observation, reward and
termination, on arrays of n vehicles at once (docs/how-to/gym.md gives the equations).

Notation: k the control step, x_{k+1} the state at its end, x_g the goal (the hover trim x*,
with the waypoint's position in place of its own for ``waypoint``), a_k in [-1, 1]^nu the
action, a* the trim's action (:meth:`Plant.actions_of_inputs` of u*), Delta t the control period.

(O1) observation  o_k = [e(x_k, x_g), omega(x_k), a_{k-1}]   (a_{k-1} only with ``previous_action``;
     a_{-1} = a*), e the error state of ``P_state_error``, omega the body rates [rad/s]
(R1) reward       r_k = b [not terminated_k] - sum_j w_j e_j(x_{k+1}, x_g)^2 - w_a |a_k - a*|^2
     w_j by the kind of entry j: w_p for positions [1/m^2], w_v velocities [s^2/m^2], w_att
     attitude (Euler angles or the rotation vector delta) [1/rad^2], w_r angle and body rates
     [s^2/rad^2], 0 for motor states (rotor speeds, currents)
(T1) terminated   max_i |e_pos,i| > box  or  R_33(x_{k+1}) < cos(tilt_limit)  or  x_{k+1} non-finite
(T2) truncated    k + 1 >= N_T = round(time_limit / Delta t)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from quadgen.model.errors import QuadgenError
from quadgen.model.signals import SignalKind

TASKS = ("hover", "waypoint")


@dataclass(frozen=True)
class TaskOptions:
    """The options of a task (keywords of ``gymnasium.make``), with their units and defaults.

    ``spread`` and ``spread_abs`` map parameter names (``model.json``'s ``model_parameters``)
    to relative and absolute spreads, drawn as ``quadgen simulate montecarlo`` draws them
    (:mod:`quadgen.gym.randomization`); None takes :data:`~quadgen.gym.randomization.DEFAULT_SPREAD`
    and :data:`~quadgen.gym.randomization.DEFAULT_SPREAD_ABS` for the parameters the model has.
    """

    control_period: float = 0.01  # [s] the lqr study's: the action is held over it
    time_limit: float = 5.0  # [s] (T2)
    box: float | None = None  # [m] (T1); None: 2 for hover, 3 for waypoint
    tilt_limit_deg: float = 60.0  # [deg] (T1)
    alive_bonus: float = 1.0  # b of (R1)
    position_weight: float = 0.05  # w_p [1/m^2]
    velocity_weight: float = 0.01  # w_v [s^2/m^2]
    attitude_weight: float = 0.05  # w_att [1/rad^2]
    rate_weight: float = 0.005  # w_r [s^2/rad^2]
    action_weight: float = 0.01  # w_a
    previous_action: bool = True  # (O1)
    randomize: bool = True  # draw the parameters at each reset; False: the file's values
    spread: dict | None = None
    spread_abs: dict | None = None
    distribution: str = "uniform"  # or "normal" (the Monte Carlo's)
    initial_tilt_deg: float = 15.0  # [deg] roll, pitch uniform in +-it (the Monte Carlo's upset)
    initial_offset: float = 1.0  # [m] x, y, z uniform in +-it
    initial_yaw_deg: float = 0.0  # [deg] yaw uniform in +-it
    goal_range: float = 1.5  # [m] waypoint: the goal's x, y, z uniform in +-it about the trim

    @property
    def max_steps(self) -> int:
        """N_T of (T2)."""
        return max(1, int(round(self.time_limit / self.control_period)))


# Each numeric option's range: (low, high, low excluded)
_RANGES = {
    "control_period": (0.0, 1.0, True),
    "time_limit": (0.0, 3600.0, True),
    "box": (0.0, 1000.0, True),
    "tilt_limit_deg": (0.0, 180.0, True),
    "alive_bonus": (0.0, 1e6, False),
    "position_weight": (0.0, 1e6, False),
    "velocity_weight": (0.0, 1e6, False),
    "attitude_weight": (0.0, 1e6, False),
    "rate_weight": (0.0, 1e6, False),
    "action_weight": (0.0, 1e6, False),
    "initial_tilt_deg": (0.0, 89.0, False),
    "initial_offset": (0.0, 1000.0, False),
    "initial_yaw_deg": (0.0, 180.0, False),
    "goal_range": (0.0, 1000.0, False),
}
OPTION_NAMES = tuple(f.name for f in dataclasses.fields(TaskOptions))


def task_options(task: str, options: dict, where: str) -> TaskOptions:
    """The options of ``task`` from the keywords ``options``, each checked; ``where`` starts the
    message (the environment's id).

    Raises
    ------
    QuadgenError
        One line naming the option and its value: an unknown task or option, a number out of
        its range, a flag that is not a bool, a distribution other than uniform or normal.
    """
    if task not in TASKS:
        raise QuadgenError(f"{where}: task = {task!r}: unknown; valid: {', '.join(TASKS)}")
    unknown = [k for k in options if k not in OPTION_NAMES]
    if unknown:
        raise QuadgenError(f"{where}: unknown option {unknown[0]!r}; valid: {', '.join(OPTION_NAMES)}")
    for key, value in options.items():
        if key in _RANGES and not (key == "box" and value is None):
            low, high, low_open = _RANGES[key]
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            ok = ok and (value > low if low_open else value >= low) and value <= high
            if not ok:
                bound = f"> {low:g}" if low_open else f">= {low:g}"
                raise QuadgenError(f"{where}: {key} = {value!r}: must be a number {bound} and <= {high:g}")
        elif key in ("previous_action", "randomize") and not isinstance(value, bool):
            raise QuadgenError(f"{where}: {key} = {value!r}: must be True or False")
        elif key == "distribution" and value not in ("uniform", "normal"):
            raise QuadgenError(f"{where}: distribution = {value!r}: must be 'uniform' or 'normal'")
        elif key in ("spread", "spread_abs") and value is not None and not isinstance(value, dict):
            raise QuadgenError(f"{where}: {key} = {value!r}: must be a dict of parameter name -> spread")
    chosen = dict(options)
    if chosen.get("box") is None:
        chosen["box"] = 2.0 if task == "hover" else 3.0
    result = TaskOptions(**chosen)
    if result.time_limit < result.control_period:
        raise QuadgenError(
            f"{where}: time_limit = {result.time_limit!r}: shorter than the control period {result.control_period:g} s"
        )
    return result


def error_weights(model, options: TaskOptions) -> np.ndarray:
    """w_j of (R1) for each entry of the error state (:func:`quadgen.codegen.linearize.error_states`)."""
    from quadgen.codegen.linearize import error_states

    weight_of = {
        SignalKind.POSITION: options.position_weight,
        SignalKind.VELOCITY: options.velocity_weight,
        SignalKind.ANGLE: options.attitude_weight,
        SignalKind.ANGLE_RATE: options.rate_weight,
        SignalKind.BODY_RATE: options.rate_weight,
    }
    kinds = [SignalKind.ANGLE if i is None else model.states[i].kind for _, _, i in error_states(model)]
    return np.array([weight_of.get(kind, 0.0) for kind in kinds])


def quadratic_cost(e: np.ndarray, a: np.ndarray, weights: np.ndarray, a_trim: np.ndarray, w_a: float) -> np.ndarray:
    """sum_j w_j e_j^2 + w_a |a - a*|^2 of (R1), per row (n,).  The terms are summed in index
    order (e's entries, then the action's) by a running sum, whose order does not depend on the
    number of rows (``np.sum`` sums pairwise, in an order that depends on the array's shape)."""
    da = a - a_trim
    terms = np.concatenate([weights * (e * e), w_a * (da * da)], axis=1)
    return np.cumsum(terms, axis=1)[:, -1]


def terminated(
    e: np.ndarray,
    cost: np.ndarray,
    tilt_cosine: np.ndarray,
    stopped: np.ndarray,
    position_columns,
    options: TaskOptions,
) -> np.ndarray:
    """(T1) per row (n,) bool: the position error leaves the box, the tilt exceeds its limit, or
    the state turned non-finite (``stopped``; or a cost or tilt that is not finite: a NaN or
    infinity in e reaches the cost, whose weights on the positions and attitude are > 0)."""
    out = np.asarray(stopped, bool) | ~np.isfinite(cost) | ~np.isfinite(tilt_cosine)
    with np.errstate(invalid="ignore"):
        out |= np.max(np.abs(e[:, position_columns]), axis=1) > options.box
        out |= tilt_cosine < math.cos(math.radians(options.tilt_limit_deg))
    return out
