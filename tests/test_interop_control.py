"""python-control bridge: the exported controller closed with the sampled plant in
python-control reproduces ``proxsmc.simulate``; python-control plants come in as plants."""

from __future__ import annotations

import math

import numpy as np
import pytest

ct = pytest.importorskip("control")

import proxsmc  # noqa: E402
from proxsmc import ParameterError  # noqa: E402
from proxsmc.interop import control as pc  # noqa: E402
from proxsmc.simulate import execute, prepare, result_from  # noqa: E402

STATE_NAMES, from_nlsys, initial_state = pc.STATE_NAMES, pc.from_nlsys, pc.initial_state
plant_to_nlsys, to_nlsys = pc.plant_to_nlsys, pc.to_nlsys

TOL = 1e-9


def closed_loop(run, controller=None):
    """The exported controller and the sampled plant, interconnected in python-control."""
    ctrl = to_nlsys(controller or run.controller, name="ctrl")
    plant = plant_to_nlsys(run.plant, run.T, substeps=run.substeps,
                           disturbance=run.disturbance, name="plant",
                           integrator=run.integrator)
    return ct.interconnect(
        [ctrl, plant], inplist=["ctrl.qd", "ctrl.qd_dot", "ctrl.qd_ddot"],
        inputs=["qd", "qd_dot", "qd_ddot"], outlist=["plant.q", "plant.qdot", "ctrl.u"],
        outputs=["q", "qdot", "u"],
        connections=[["ctrl.q", "plant.q"], ["ctrl.qdot", "plant.qdot"],
                     ["plant.u", "ctrl.u"]])


def respond(run, controller=None):
    loop = closed_loop(run, controller)
    x0 = [*initial_state(run.controller, run.q0, run.qdot0), run.q0, run.qdot0]
    return ct.input_output_response(loop, run.times(), run.ref_array(), x0)


def worst_rel(a, b):
    """Largest |a - b| relative to the largest |b| of the signal."""
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


CASES = {
    "pma-epsmc": ("pma-tracking", None, {}),
    "pendulum-psmc": ("pendulum-tracking", "psmc",
                      dict(T=0.001, KP=10000.0, KI=50.0, KD=200.0, H=0.1, F=20.0)),
    "msd-pid-disturbed": ("msd-tracking", "pid", dict(T=0.001, KP=500.0, KI=200.0, KD=20.0)),
    "maglev-smc-bl": ("maglev-regulation", "smc-bl", dict(T=0.001, H=10.0, Gamma=5.0,
                                                           phi=0.01)),
}


def case_run(case, duration=0.4):
    name, ctype, gains = CASES[case]
    sc = proxsmc.load_scenario(name).with_values({"simulation.duration": duration})
    if ctype is not None:
        sc = sc.with_controller(ctype, **gains)
    if case == "msd-pid-disturbed":
        sc = sc.with_values({"disturbance.type": "sine", "disturbance.amplitude": 3.0,
                             "disturbance.frequency": 2.0})
    return sc.run()


@pytest.mark.parametrize("case", list(CASES))
def test_closed_loop_in_python_control_matches_simulate(case):
    run = case_run(case)
    ref = result_from(run, *execute(run))
    resp = respond(run)
    for i, name in enumerate(("q", "qdot", "u")):
        err = worst_rel(resp.outputs[i], ref[name])
        assert err <= TOL, f"{case}: {name} differs from simulate by {err:.3g} (relative)"
    # the states x[k+1] are the controller's own state after step k: the proxy position
    if run.controller.is_proxy:
        p_next = resp.states[STATE_NAMES.index("p"), 1:]
        assert worst_rel(p_next, ref["p"][:-1]) <= TOL


def test_a_perturbed_controller_is_detected():
    """The 1e-9 comparison is sharp enough to see a gain changed by one part in 1e6."""
    run = case_run("pma-epsmc")
    ref = result_from(run, *execute(run))
    wrong = run.controller.replace(KP=run.controller.KP * (1 + 1e-6))
    resp = respond(run, wrong)
    assert worst_rel(resp.outputs[2], ref["u"]) > TOL


def test_exported_system_layout():
    run = case_run("pma-epsmc")
    sys = to_nlsys(run.controller)
    assert sys.isdtime(strict=True) and sys.dt == run.T
    assert sys.input_labels == ["q", "qdot", "qd", "qd_dot", "qd_ddot"]
    assert sys.output_labels == ["u"]
    assert sys.state_labels == list(STATE_NAMES)


def test_initial_state_is_the_reset_state_and_one_step_equals_the_class():
    sc = proxsmc.load_scenario("pendulum-tracking")
    ctrl = sc.controller
    sys = to_nlsys(ctrl)
    x0 = initial_state(ctrl, 0.2, -0.1)
    ctrl.reset(0.2, -0.1)
    np.testing.assert_array_equal(x0, ctrl.state)
    u_in = [0.2, -0.1, 0.25, 0.3, -1.0]
    u_sys = sys.output(0.0, x0, u_in)[0]
    x1 = sys.dynamics(0.0, x0, u_in)
    u_cls = ctrl.step(0.0, *u_in)
    assert u_sys == u_cls
    np.testing.assert_array_equal(x1, ctrl.state)


def test_initial_proxy_position_override():
    ctrl = proxsmc.load_scenario("pma-tracking").controller
    assert initial_state(ctrl, 0.03, 0.0, p0=0.031)[STATE_NAMES.index("p")] == 0.031


def test_controller_without_model_is_refused():
    with pytest.raises(ParameterError, match="no nominal model"):
        to_nlsys(proxsmc.PID(T=0.001, KP=1.0))


def test_plant_to_nlsys_validates():
    plant = proxsmc.MassSpringDamper()
    with pytest.raises(ParameterError, match="substeps"):
        plant_to_nlsys(plant, 0.001, substeps=0)
    with pytest.raises(ParameterError, match="T must"):
        plant_to_nlsys(plant, -1.0, substeps=1)


# -- from_nlsys ---------------------------------------------------------------------------
M, C, K = 1.0, 2.0, 20.0


def msd_nlsys():
    """The mass-spring-damper written independently as a python-control system."""
    def upd(t, x, u, params):
        return [x[1], (u[0] - params["c"] * x[1] - params["k"] * x[0]) / params["m"]]

    return ct.nlsys(upd, None, inputs=["u"], states=["q", "qdot"], outputs=["q", "qdot"],
                    params={"m": M, "c": C, "k": K})


def test_from_nlsys_gives_the_plant_it_describes():
    plant = from_nlsys(msd_nlsys(), u_min=-100.0, u_max=100.0)
    for q, v in ((0.1, -0.3), (-0.5, 2.0)):
        f, b = plant.fb(q, v, 0.0)
        assert f == pytest.approx((-C * v - K * q) / M, rel=1e-12)
        assert b == pytest.approx(1.0 / M, rel=1e-12)
    assert plant.b_sign == 1.0
    # and it simulates like the built-in mass-spring-damper (pure-Python path vs compiled)
    ctrl = proxsmc.EPSMC(T=0.001, KP=2500.0, KD=100.0, H=10.0, Gamma=20.0)
    ref = proxsmc.Sine(amplitude=0.1, frequency=1.0)
    opts = dict(duration=0.2, q0=0.0, substeps=1)
    a = proxsmc.simulate(plant, ctrl, ref, **opts)
    b = proxsmc.simulate(proxsmc.MassSpringDamper(m=M, c=C, k=K), ctrl, ref, **opts)
    for name in ("q", "u"):
        assert worst_rel(a[name], b[name]) <= TOL


def test_from_nlsys_params_override_and_negative_b():
    def upd(t, x, u, params):
        return [x[1], params["g"] - params["k"] * u[0] / x[0] ** 2]

    sys = ct.nlsys(upd, None, inputs=1, states=2, params={"g": 9.81, "k": 2e-3})
    plant = from_nlsys(sys, u_min=0.0, u_max=4.0, params={"k": 1e-3},
                       probes=[(0.01, 0.0), (0.02, 0.1)])
    f, b = plant.fb(0.01, 0.0, 0.0)
    assert f == pytest.approx(9.81, rel=1e-12)
    assert b == pytest.approx(-10.0, rel=1e-9)
    assert plant.b_sign == -1.0


def test_from_nlsys_refuses_a_plant_not_affine_in_u():
    def upd(t, x, u, params):
        return [x[1], -x[0] + u[0] ** 2]

    sys = ct.nlsys(upd, None, inputs=1, states=2)
    with pytest.raises(ParameterError, match="not affine in u"):
        from_nlsys(sys, u_min=-1.0, u_max=3.0)


def test_from_nlsys_refuses_wrong_structure():
    def swapped(t, x, u, params):
        return [-x[0] + u[0], x[0]]

    with pytest.raises(ParameterError, match="state 0 must be q"):
        from_nlsys(ct.nlsys(swapped, None, inputs=1, states=2), u_min=-1.0, u_max=1.0)
    three = ct.nlsys(lambda t, x, u, p: [x[1], x[2], u[0]], None, inputs=1, states=3)
    with pytest.raises(ParameterError, match="2 states"):
        from_nlsys(three, u_min=-1.0, u_max=1.0)
    disc = ct.nlsys(lambda t, x, u, p: [x[1], u[0]], None, inputs=1, states=2, dt=0.01)
    with pytest.raises(ParameterError, match="continuous-time"):
        from_nlsys(disc, u_min=-1.0, u_max=1.0)
    with pytest.raises(ParameterError, match="NonlinearIOSystem"):
        from_nlsys(object(), u_min=-1.0, u_max=1.0)


def test_from_nlsys_refuses_probes_outside_the_domain():
    def upd(t, x, u, params):
        return [x[1], 9.81 - 1e-3 * u[0] / x[0] ** 2]

    with np.errstate(divide="ignore", invalid="ignore"), \
            pytest.raises(ParameterError, match="not finite"):
        from_nlsys(ct.nlsys(upd, None, inputs=1, states=2), u_min=0.0, u_max=4.0)
    assert math.isfinite(from_nlsys(ct.nlsys(upd, None, inputs=1, states=2), u_min=0.0,
                                    u_max=4.0, probes=[(0.01, 0.0)]).fb(0.01, 0.0)[1])


def test_user_defined_plant_and_model_close_the_loop_like_simulate():
    """The pure-Python path: a python-control plant as model and plant, both ends."""
    plant = from_nlsys(msd_nlsys(), u_min=-100.0, u_max=100.0)
    ctrl = proxsmc.EPSMC(T=0.001, KP=2500.0, KD=100.0, H=10.0, Gamma=20.0).with_model(plant)
    ref = proxsmc.Sine(amplitude=0.1, frequency=1.0)
    run = prepare(plant, ctrl, ref, duration=0.1, q0=0.0, substeps=1)
    expected = result_from(run, *execute(run))
    resp = respond(run)
    for i, name in enumerate(("q", "qdot", "u")):
        assert worst_rel(resp.outputs[i], expected[name]) <= TOL
