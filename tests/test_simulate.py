"""Simulation: the paper's vertical studies against the closed forms (20)-(23), ground events."""

import numpy as np
import pytest

from helpers import z16_of_the_paper
from quadgen.model import load_parameters
from quadgen.model.errors import QuadgenError
from quadgen.model.kinematics import ThrustPulse, VerticalMotion
from quadgen.model.signals import SignalKind
from quadgen.sims.simulate import Segment, simulate, thrust_schedule

# Section IV's studies: (pulses, horizon).  The third study (velocity and acceleration of the
# second) is checked on the second run's z_dot and on the model's acceleration.
STUDIES = {
    "10N-1s": ((ThrustPulse(0.0, 1.0, 10.0),), 16.0),
    "19.8N-2s": ((ThrustPulse(0.0, 2.0, 19.8),), 16.0),
    "15N-twice": ((ThrustPulse(0.0, 1.0, 15.0), ThrustPulse(3.0, 4.0, 15.0)), 16.0),
}
KINEMATIC_TOLERANCE = 1e-9  # m, issue #3; CVODES at rtol = atol = 1e-12, RK4 exact for quadratics


@pytest.mark.parametrize("integrator", ["cvodes", "rk4"])
@pytest.mark.parametrize("inputs", ["wrench", "speed"])
@pytest.mark.parametrize("study", sorted(STUDIES))
def test_vertical_studies_match_closed_form(functions_factory, paper_params, integrator, inputs, study):
    pulses, t_end = STUDIES[study]
    fns = functions_factory(rotation="exact", inputs=inputs, frame="plus")
    run = simulate(
        fns, np.zeros(fns.model.nx), thrust_schedule(fns, pulses, t_end), t_end, integrator=integrator, dt=0.01
    )
    ref = VerticalMotion(pulses, m=paper_params["m"], g=paper_params["g"])
    z, v, a = ref.state(run.t)
    assert np.max(np.abs(run.state("z") - z)) < KINEMATIC_TOLERANCE
    assert np.max(np.abs(run.state("z_dot") - v)) < KINEMATIC_TOLERANCE
    switches = {t for p in pulses for t in (p.t_start, p.t_end)}
    assert switches <= set(run.t.tolist())  # switch times are hit exactly
    ivz = fns.model.state_index_of(SignalKind.VELOCITY, axis="z")
    accel = np.array([float(fns.dynamics(x, u)[ivz]) for x, u in zip(run.x[::50], run.u[::50])])
    np.testing.assert_allclose(accel, a[::50], rtol=0, atol=1e-12)
    for name in ("x", "y", "phi", "theta", "psi"):
        assert np.max(np.abs(run.state(name))) == 0.0


def test_the_19_8_newton_study_ends_at_the_closed_form(functions_factory):
    pulses, t_end = STUDIES["19.8N-2s"]
    fns = functions_factory(rotation="paper", inputs="wrench", frame="plus")
    run = simulate(fns, np.zeros(fns.model.nx), thrust_schedule(fns, pulses, t_end), t_end)
    assert run.state("z")[-1] == pytest.approx(z16_of_the_paper(load_parameters()), abs=1e-6)
    assert run.t[-1] == 16.0


@pytest.mark.parametrize("integrator", ["cvodes", "rk4"])
def test_ground_stop_and_clamp(functions_factory, paper_params, integrator):
    fns = functions_factory(rotation="paper", inputs="speed", frame="plus")
    pulses = (ThrustPulse(0.0, 1.0, 10.0), ThrustPulse(5.0, 9.0, 8.0))
    m, g = paper_params["m"], paper_params["g"]
    a = 10.0 / m - g
    v1, z1 = a, a / 2
    t_contact = 1.0 + (v1 + np.sqrt(v1**2 + 2 * g * z1)) / g  # eq. (23) solved for z = 0
    stop = simulate(
        fns, np.zeros(fns.model.nx), thrust_schedule(fns, pulses, 12.0), 12.0, integrator=integrator, ground="stop"
    )
    (event,) = stop.events
    assert event.kind == "ground" and event.t == pytest.approx(t_contact, abs=1e-9)
    assert stop.t[-1] == event.t and abs(stop.state("z")[-1]) < 1e-9
    clamp = simulate(
        fns, np.zeros(fns.model.nx), thrust_schedule(fns, pulses, 12.0), 12.0, integrator=integrator, ground="clamp"
    )
    assert [e.kind for e in clamp.events] == ["ground", "liftoff"]
    assert clamp.events[1].t == 5.0
    resting = (clamp.t > t_contact) & (clamp.t <= 5.0)
    assert np.all(clamp.state("z")[resting] == 0.0) and np.all(clamp.state("z_dot")[resting] == 0.0)
    a2 = 8.0 / m - g  # from rest on the ground at t = 5 s
    z9 = 0.5 * a2 * 4.0**2
    assert clamp.state("z")[np.searchsorted(clamp.t, 9.0)] == pytest.approx(z9, abs=1e-9)


def test_state_lookup_and_bad_schedules(functions_factory):
    fns = functions_factory(rotation="paper", inputs="speed", frame="plus")
    run = simulate(fns, np.zeros(fns.model.nx), [Segment(0.0, (300.0,) * 4)], 0.1)
    assert run.state("z").shape == run.t.shape and run.u.shape == (len(run.t), 4)
    with pytest.raises(KeyError, match="no state 'q'"):
        run.state("q")
    with pytest.raises(QuadgenError, match="start at t = 0"):
        simulate(fns, np.zeros(fns.model.nx), [Segment(1.0, (300.0,) * 4)], 2.0)
    with pytest.raises(QuadgenError, match="4 inputs"):
        simulate(fns, np.zeros(fns.model.nx), [Segment(0.0, (300.0,))], 2.0)
    with pytest.raises(QuadgenError, match="integrator"):
        simulate(fns, np.zeros(fns.model.nx), [Segment(0.0, (300.0,) * 4)], 2.0, integrator="euler")


def test_a_quaternion_start_that_is_not_unit_is_refused(functions_factory):
    """q = 0 (a zero state) is no attitude: R(q) = 0 and the thrust would vanish.  simulate
    refuses a start whose |q| is not 1 and says how to set one."""
    fns = functions_factory(rotation="quaternion", inputs="wrench", frame="plus", inductance=False)
    schedule = [Segment(0.0, (9.81 * fns.model.params["m"], 0.0, 0.0, 0.0))]
    with pytest.raises(QuadgenError, match="norm 0, not 1 .set an attitude with model.with_attitude"):
        simulate(fns, np.zeros(fns.model.nx), schedule, 1.0)
    level = fns.model.with_attitude(np.zeros(fns.model.nx), 0.0, 0.0, 0.0)
    assert abs(simulate(fns, level, schedule, 1.0).state("z")[-1]) < 1e-9  # hovers: T = m g, level


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((1.0, 0.5, 10.0), r"on \[1, 0.5\) s: needs 0 <= t_start < t_end"),
        ((-1.0, 0.5, 10.0), "needs 0 <= t_start < t_end"),
        ((0.0, 1.0, -5.0), "a thrust is >= 0"),
        ((0.0, float("inf"), 5.0), "must be finite numbers"),
    ],
)
def test_a_thrust_pulse_that_cannot_be_is_refused(args, message):
    """ThrustPulse accepted an end before its start; a pulse after the horizon never acts."""
    with pytest.raises(QuadgenError, match=message):
        ThrustPulse(*args)


def test_a_pulse_after_the_horizon_is_refused(functions_factory):
    fns = functions_factory(rotation="paper", inputs="speed", frame="plus", inductance=False)
    with pytest.raises(QuadgenError, match=r"starts at or after the horizon 4 s: it would never act"):
        thrust_schedule(fns, (ThrustPulse(0.0, 1.0, 10.0), ThrustPulse(5.0, 6.0, 10.0)), 4.0)


def test_a_segment_cvodes_gives_up_on_is_one_line(functions_factory):
    """CVODES's failure (here CV_TOO_MUCH_WORK, its step budget cut to 5) is a QuadgenError of one
    line naming the code, not CasADi's RuntimeError and traceback."""
    from quadgen.sims.simulate import _CvodesStepper

    fns = functions_factory(rotation="exact", inputs="speed", frame="plus")
    stepper = _CvodesStepper(fns, 1e-10, 1e-10)
    stepper._opts["max_num_steps"] = 5
    x0 = fns.model.with_attitude(np.zeros(fns.model.nx), 0.0, 0.0, 0.0)
    with pytest.raises(QuadgenError) as err:
        stepper.grid(x0, np.full(4, 400.0), 1.0, 2)
    message = str(err.value)
    assert len(message.splitlines()) == 1 and "CV_TOO_MUCH_WORK" in message and "2 s" in message
