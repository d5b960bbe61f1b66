"""The clipped-LQR closed loop of the studies (sims/closed_loop.py): the law against hand
computations on a two-state toy system, the runner's bookkeeping (saturated periods, dead
inputs, a per-period reference and law, the stop callback, a non-finite state) on a toy plant
whose steps are known in closed form, and the runner on the generated C against the C's own
closed loop, P_simulate_feedback."""

import casadi as ca
import numpy as np
import pytest

from helpers import DOUBLE_RTOL
from quadgen.codegen.c_runtime import BATCH_DONE, NonFiniteState
from quadgen.sims.closed_loop import END_OF_RUN, NON_FINITE, ClippedLqr, run_closed_loop


def _toy_error() -> ca.Function:
    x, r = ca.SX.sym("x", 2), ca.SX.sym("r", 2)
    return ca.Function("error", [x, r], [x - r])


def _toy_law(**changes) -> ClippedLqr:
    """K = [[1, 2], [0, 3]], x_ref = (0.5, 0), u_ref = (2, 1), limits [0, 1] on both inputs."""
    fields = dict(
        K=np.array([[1.0, 2.0], [0.0, 3.0]]),
        x_ref=np.array([0.5, 0.0]),
        u_ref=np.array([2.0, 1.0]),
        u_min=np.zeros(2),
        u_max=np.ones(2),
        error=_toy_error(),
    )
    return ClippedLqr(**{**fields, **changes})


def test_the_law_is_the_hand_computation():
    law = _toy_law()
    x = np.array([1.0, 0.5])  # e = (0.5, 0.5), K e = (1.5, 1.5), u_ref - K e = (0.5, -0.5)
    np.testing.assert_array_equal(law.unclipped(x), [0.5, -0.5])
    u, saturated = law(x)
    np.testing.assert_array_equal(u, [0.5, 0.0])
    assert saturated is True
    u, saturated = law(x, clip=False)
    np.testing.assert_array_equal(u, [0.5, -0.5])
    assert saturated is False
    # inside the limits: e = (0.25, 0.25), K e = (0.75, 0.75), u = (1.25, 0.25) -> clipped to (1, 0.25)
    u, saturated = law(np.array([0.75, 0.25]))
    np.testing.assert_array_equal(u, [1.0, 0.25])
    assert saturated
    # at the reference: u = u_ref = (2, 1), the first input beyond u_max
    u, saturated = law(law.x_ref)
    np.testing.assert_array_equal(u, [1.0, 1.0])
    assert saturated
    # another reference: x_ref = x gives e = 0
    u, _ = law(x, x_ref=x, clip=False)
    np.testing.assert_array_equal(u, law.u_ref)


def test_dead_inputs_are_zero_after_the_clip_and_do_not_count_as_saturation():
    law = _toy_law(u_max=np.array([5.0, 5.0]))
    x = np.array([0.75, 0.25])  # u = (1.25, 0.25), within [0, 5]
    u, saturated = law(x, dead=[0])
    np.testing.assert_array_equal(u, [0.0, 0.25])
    assert not saturated
    u, saturated = law(np.array([1.0, 0.5]), dead=[1])  # u = (0.5, -0.5): the clip acts on input 1, then it is dead
    np.testing.assert_array_equal(u, [0.5, 0.0])
    assert saturated
    u, _ = law(x, clip=False, dead=(0, 1))
    np.testing.assert_array_equal(u, [0.0, 0.0])


def test_the_symbolic_law_is_the_numeric_one():
    """On CasADi symbols (the Monte Carlo's CasADi period): fmin/fmax, the same numbers."""
    x = ca.SX.sym("x", 2)
    K, x_ref = ca.SX.sym("K", 2, 2), ca.SX.sym("x_ref", 2)
    u_ref, u_min, u_max = ca.SX.sym("u_ref", 2), ca.SX.sym("u_min", 2), ca.SX.sym("u_max", 2)
    symbolic = ClippedLqr(K, x_ref, u_ref, u_min, u_max, _toy_error()).symbolic(x)
    f = ca.Function("law", [x, K, x_ref, u_ref, u_min, u_max], [symbolic])
    law = _toy_law()
    for state in ([1.0, 0.5], [0.75, 0.25], [0.5, 0.0], [-3.0, 2.0]):
        got = np.array(f(state, law.K, law.x_ref, law.u_ref, law.u_min, law.u_max)).ravel()
        np.testing.assert_array_equal(got, law(np.array(state))[0])


class ToyPlant:
    """A stand-in for CModel.simulate: each step is x <- (x_0 + dt u_0, x_1 + dt u_1) exactly
    (dt = 0.5 and quarter-integer numbers, so no rounding); a step whose result has |x_0| >
    ``blow_up`` is non-finite, as the C reports it (NonFiniteState, .step = that step)."""

    nu = 2

    def __init__(self, blow_up=np.inf):
        self.blow_up = blow_up
        self.calls = []

    def simulate(self, x0, u, dt):
        self.calls.append((np.array(x0), np.array(u), dt))
        rows = [np.array(x0, float)]
        for j, uj in enumerate(u):
            nxt = rows[-1] + dt * uj
            if abs(nxt[0]) > self.blow_up:
                raise NonFiniteState("toy: non-finite", step=j, states=np.array(rows))
            rows.append(nxt)
        return np.array(rows)


def test_the_runner_flies_the_law_period_by_period():
    """Two RK4 steps of 0.5 a period: x_{k+1} = x_k + u_k.  From x0 = (1, 0.5), x_ref = (0.5, 0):
    period 0: u = clip((0.5, -0.5)) = (0.5, 0) [saturated], x1 = (1.5, 0.5);
    period 1: e = (1, 0.5), u_ref - K e = (0, -0.5) -> (0, 0) [saturated], x2 = (1.5, 0.5); and so on."""
    plant = ToyPlant()
    run = run_closed_loop(plant, _toy_law(), np.array([1.0, 0.5]), 3, 2, 0.5)
    np.testing.assert_array_equal(run.states, [[1.0, 0.5], [1.5, 0.5], [1.5, 0.5], [1.5, 0.5]])
    np.testing.assert_array_equal(run.inputs, [[0.5, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert run.saturated == 3 and run.ended == END_OF_RUN and run.nonfinite is None
    assert len(plant.calls) == 3
    for k, (x0, u, dt) in enumerate(plant.calls):  # from x_k, the input held over the period's n_sub steps
        np.testing.assert_array_equal(x0, run.states[k])
        np.testing.assert_array_equal(u, [run.inputs[k]] * 2)
        assert dt == 0.5
    # unclipped: x_{k+1} = x_k + u_ref - K (x_k - x_ref), no saturated period
    run = run_closed_loop(ToyPlant(), _toy_law(), np.array([1.0, 0.5]), 2, 2, 0.5, clip=False)
    np.testing.assert_array_equal(run.inputs[0], [0.5, -0.5])
    np.testing.assert_array_equal(run.states[1], [1.5, 0.0])  # then e = (1, 0): u = (1, 1)
    np.testing.assert_array_equal(run.states[2], [2.5, 1.0])
    assert run.saturated == 0


def test_saturated_periods_are_counted_once_each():
    """u_min = (-5, -0.25): period 0 u = (0.5, -0.5) clips input 1 to -0.25, x1 = (1.5, 0.25);
    period 1: e = (1, 0.25), u = (2 - 1.5, 1 - 0.75) = (0.5, 0.25), within the limits, x2 = (2, 0.5);
    period 2: e = (1.5, 0.5), u = (-0.5, -0.5), input 1 clipped again."""
    law = _toy_law(u_min=np.array([-5.0, -0.25]), u_max=np.array([5.0, 5.0]))
    run = run_closed_loop(ToyPlant(), law, np.array([1.0, 0.5]), 2, 2, 0.5)
    np.testing.assert_array_equal(run.inputs, [[0.5, -0.25], [0.5, 0.25]])
    assert run.saturated == 1
    run = run_closed_loop(ToyPlant(), law, np.array([1.0, 0.5]), 3, 2, 0.5)
    np.testing.assert_array_equal(run.inputs[2], [-0.5, -0.25])
    assert run.saturated == 2
    run = run_closed_loop(ToyPlant(), law, np.array([1.0, 0.5]), 3, 2, 0.5, clip=False)
    assert run.saturated == 0


def test_reference_law_and_dead_inputs_may_change_with_the_period():
    refs = []

    def reference(k):
        refs.append(k)
        return np.array([0.5 + k, 0.0])

    base = _toy_law(u_min=np.full(2, -10.0), u_max=np.full(2, 10.0))
    other = _toy_law(u_ref=np.array([0.0, 0.0]), u_min=np.full(2, -10.0), u_max=np.full(2, 10.0))
    run = run_closed_loop(
        ToyPlant(),
        lambda k: base if k < 2 else other,
        np.array([0.5, 0.0]),
        3,
        1,
        0.5,
        reference=reference,
        dead=lambda k: [1] if k >= 1 else (),
    )
    assert refs == [0, 1, 2]
    # k = 0: e = 0, u = u_ref = (2, 1); x1 = (1.5, 0.5)
    # k = 1: e = (1.5 - 1.5, 0.5) = (0, 0.5), u = (2 - 1, 1 - 1.5) = (1, -0.5), input 1 dead -> (1, 0); x2 = (2, 0.5)
    # k = 2: the other law, e = (2 - 2.5, 0.5) = (-0.5, 0.5), u = -(K e) = -(0.5, 1.5), dead -> (-0.5, 0)
    np.testing.assert_array_equal(run.inputs, [[2.0, 1.0], [1.0, 0.0], [-0.5, 0.0]])
    np.testing.assert_array_equal(run.states[-1], [1.75, 0.5])


def test_the_stop_callback_ends_the_run_keeping_its_state():
    seen = []

    def stop(k, x):
        seen.append((k, x.copy()))
        return "too far" if x[0] > 1.2 else None

    run = run_closed_loop(ToyPlant(), _toy_law(), np.array([1.0, 0.5]), 5, 2, 0.5, stop=stop)
    assert run.ended == "too far" and run.nonfinite is None
    assert [k for k, _ in seen] == [0]
    np.testing.assert_array_equal(run.states, [[1.0, 0.5], [1.5, 0.5]])  # x1 kept
    np.testing.assert_array_equal(run.inputs, [[0.5, 0.0]])
    never = run_closed_loop(ToyPlant(), _toy_law(), np.array([1.0, 0.5]), 3, 2, 0.5, stop=lambda k, x: None)
    assert never.ended == END_OF_RUN and len(never.states) == 4


def test_a_non_finite_state_ends_the_run_where_the_c_stopped():
    """The unclipped toy oscillates outwards (I - K has the eigenvalue -2): x = (1, 0.5), (1.5, 0),
    (2.5, 1), (0.5, -1), then u = (4, 4), whose second step takes x_0 to 4.5; with |x_0| > 3
    non-finite that is step 1 of period 3."""
    run = run_closed_loop(ToyPlant(blow_up=3.0), _toy_law(), np.array([1.0, 0.5]), 10, 2, 0.5, clip=False)
    assert run.ended == NON_FINITE and run.nonfinite == (3, 1)
    np.testing.assert_array_equal(run.states, [[1.0, 0.5], [1.5, 0.0], [2.5, 1.0], [0.5, -1.0]])  # finite only
    assert run.inputs.shape == (4, 2)  # the input of the period that diverged is kept
    np.testing.assert_array_equal(run.inputs[3], [4.0, 4.0])
    assert run.saturated == 0


def test_on_period_counts_the_periods_flown_to_a_finite_state():
    flown = []
    run_closed_loop(ToyPlant(), _toy_law(), np.array([1.0, 0.5]), 4, 2, 0.5, on_period=flown.append)
    assert flown == [0, 1, 2, 3]
    flown.clear()
    run = run_closed_loop(
        ToyPlant(blow_up=3.0), _toy_law(), np.array([1.0, 0.5]), 10, 2, 0.5, clip=False, on_period=flown.append
    )
    assert run.nonfinite == (3, 1) and flown == [0, 1, 2]  # not the period that diverged


def test_no_period_is_an_empty_run():
    run = run_closed_loop(ToyPlant(), _toy_law(), np.array([1.0, 0.5]), 0, 2, 0.5)
    assert run.states.shape == (1, 2) and run.inputs.shape == (0, 2) and run.ended == END_OF_RUN


def test_the_runner_on_the_generated_c_is_p_simulate_feedback(compiled):
    """The paper's quadrotor from a 30 deg roll and a 3 m offset, the LQR study's design: the
    runner (NumPy law, P_simulate per period) and the C's closed loop (P_simulate_feedback) agree
    to rounding (K e is summed by BLAS here, in the error-state order there)."""
    from quadgen.codegen.linearize import linearize, state_error_function
    from quadgen.codegen.trim import solve_hover
    from quadgen.sims import lqr_hover
    from quadgen.sims.study_configs import LqrConfig

    fns, cmodel = compiled()
    model = fns.model
    trim = solve_hover(fns)
    lin = linearize(fns, trim, dt=0.01)
    Q, R = lqr_hover.weights(model, LqrConfig(model.params))
    K = lqr_hover.design(lin.Ad, lin.Bd, Q, R)
    u_min, u_max = lqr_hover.actuator_limits(model.params, model)
    law = ClippedLqr(K, trim.x, trim.u, u_min, u_max, state_error_function(model))
    x0 = model.with_attitude(trim.x, np.radians(30.0), 0.0, 0.0)
    x0[model.state_index("x")] += 3.0
    run = run_closed_loop(cmodel, law, x0, 400, 5, 0.002)
    assert run.ended == END_OF_RUN and run.saturated > 0  # the upset saturates the rotors at first
    states, status = cmodel.simulate_feedback(x0[None, :], K, trim.x, trim.u, u_min, u_max, 0.002, 5, 400)
    assert list(status) == [BATCH_DONE]
    scale = np.maximum(1.0, np.max(np.abs(run.states), axis=0))
    assert np.max(np.abs(run.states - states[0]) / scale) < DOUBLE_RTOL
    assert np.max(np.abs(run.states[-1] - trim.x)) < 0.3  # it recovers from 3 m


@pytest.mark.parametrize("callable_law", [False, True])
def test_a_law_given_as_a_function_of_the_period_is_called_with_it(callable_law):
    law = _toy_law()
    calls = []

    def law_of(k):
        calls.append(k)
        return law

    run = run_closed_loop(ToyPlant(), law_of if callable_law else law, np.array([1.0, 0.5]), 3, 2, 0.5)
    assert calls == ([0, 1, 2] if callable_law else [])
    np.testing.assert_array_equal(run.inputs, [[0.5, 0.0], [0.0, 0.0], [0.0, 0.0]])
