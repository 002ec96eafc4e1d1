"""The closed loop of one run as a Python user writes it: python-control and a plain loop.

The plant is what such a user types: the PMA's right-hand side (Reynolds model, stable form)
in pure Python, stepped by a pure-Python RK4 with a fixed number of substeps per period under
the held input (python-control 0.10 does not mix continuous and discrete systems, so the
plant is discretized by hand).  The controller is proxsmc's own (``Controller.step``, or
``proxsmc.interop.control.to_nlsys`` for python-control): what is compared is the loop
around it.  Like :mod:`yardstick`, this restates the plant on purpose (a benchmark, not
part of proxsmc); ``run.py`` compares its trajectories with ``proxsmc.simulate``.
"""

from __future__ import annotations

import numpy as np


def pma_hold(plant, substeps: int):
    """``hold(q, v, T, u) -> (q, v)``: the PMA over one period under a held pressure ``u``
    [kPa], ``substeps`` RK4 steps, pure Python (no disturbance)."""
    m, g = float(plant.mass), float(plant.g)
    K0, K1, F0, F1 = float(plant.K0), float(plant.K1), float(plant.F0), float(plant.F1)
    B0i, B1i, B0d, B1d = float(plant.B0i), float(plant.B1i), float(plant.B0d), float(plant.B1d)

    def hold(q, v, T, u):
        h = T / substeps
        F = (F0 + F1 * u) / m - g
        K = (K0 + K1 * u) / m
        Bi = (B0i + B1i * u) / m
        Bd = (B0d + B1d * u) / m

        def acc(x, y):
            return F - K * x - (Bi if y >= 0.0 else Bd) * y

        for _ in range(substeps):
            a1 = acc(q, v)
            q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
            a2 = acc(q2, v2)
            q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = acc(q3, v3)
            q4, v4 = q + h * v3, v + h * a3
            a4 = acc(q4, v4)
            q, v = (q + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4),
                    v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))
        return q, v

    return hold


def plain_loop(run, substeps: int):
    """``controller.step`` and :func:`pma_hold` in a Python for loop; returns (q, u)."""
    c = run.controller.replace()
    hold = pma_hold(run.plant, substeps)
    ref = run.ref_array()
    q, v = float(run.q0), float(run.qdot0)
    T, N = run.T, run.N
    u_min, u_max = run.plant.u_min, run.plant.u_max
    qs = np.empty(N + 1)
    us = np.empty(N + 1)
    c.reset(q, v)
    for k in range(N + 1):
        u = min(max(c.step(k * T, q, v, ref[0, k], ref[1, k], ref[2, k]), u_min), u_max)
        qs[k] = q
        us[k] = u
        if k < N:
            q, v = hold(q, v, T, u)
    return qs, us


def python_control_loop(run, substeps: int):
    """The loop as python-control 0.10 systems: the controller as a discrete ``nlsys``
    (``to_nlsys``), the plant as a discrete ``nlsys`` whose update is :func:`pma_hold`,
    closed by ``interconnect`` and run by ``input_output_response``.  Returns a function
    of no arguments giving (q, u), and python-control's version."""
    import control as ct

    from proxsmc.interop.control import initial_state, to_nlsys

    hold = pma_hold(run.plant, substeps)
    T = run.T
    u_min, u_max = run.plant.u_min, run.plant.u_max

    def update(t, x, u, params):
        uk = min(max(float(u[0]), u_min), u_max)
        return np.array(hold(float(x[0]), float(x[1]), T, uk))

    def output(t, x, u, params):
        return np.array([x[0], x[1]])

    def build():
        ctrl = to_nlsys(run.controller, name="ctrl")
        plant = ct.nlsys(update, output, inputs=["u"], outputs=["q", "qdot"],
                         states=["q", "qdot"], dt=T, name="plant")
        return ct.interconnect(
            [ctrl, plant], inplist=["ctrl.qd", "ctrl.qd_dot", "ctrl.qd_ddot"],
            inputs=["qd", "qd_dot", "qd_ddot"], outlist=["plant.q", "plant.qdot", "ctrl.u"],
            outputs=["q", "qdot", "u"],
            connections=[["ctrl.q", "plant.q"], ["ctrl.qdot", "plant.qdot"],
                         ["plant.u", "ctrl.u"]])

    x0 = [*initial_state(run.controller, run.q0, run.qdot0), run.q0, run.qdot0]
    times, ref = run.times(), run.ref_array()

    def once():
        resp = ct.input_output_response(build(), times, ref, x0)
        u = np.clip(np.asarray(resp.outputs[2]), u_min, u_max)
        return np.asarray(resp.outputs[0]), u

    return once, ct.__version__
