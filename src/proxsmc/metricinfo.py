"""What each metric of :data:`proxsmc.METRICS` means: its unit and its definition.

The metrics are computed in one place (``proxsmc.engine.record``: ``metrics_add`` and
``metrics_finish``, shared by every run path); this table says in words what those functions
compute, for the documentation and for whoever reads ``metrics.json``.  ``tests/test_docs.py``
checks that it names every metric and recomputes the metrics from a recorded trajectory as
written here.  Notation: samples ``k = 0..N`` of period ``T``; ``e_k = qd_k - q_k`` (reference
minus the true position); ``u_k`` the input sent to the actuator (after saturation).
"""

from __future__ import annotations

__all__ = ["METRIC_INFO", "JOINT_METRIC_INFO", "JOINT_METRICS", "is_joint_metric"]

# name -> (unit, definition); q-unit: the plant's position unit (m for the PMA), u-unit: its
# input unit (kPa for the PMA)
METRIC_INFO: dict[str, tuple[str, str]] = {
    "rmse": ("q-unit", "root mean square tracking error, sqrt(sum_k e_k^2 / (N + 1))"),
    "max_abs_error": ("q-unit", "largest absolute tracking error, max_k |e_k|"),
    "iae": ("q-unit s", "integral of the absolute error, sum_k |e_k| T"),
    "tv_u_per_s": ("u-unit/s", "total variation of the input per second, "
                   "sum_{k>=1} |u_k - u_{k-1}| / (N T): large when the input chatters"),
    "saturated_fraction": ("-", "share of the samples with the input at or beyond a limit, "
                           "u_k <= u_min or u_k >= u_max"),
    "overshoot": ("-", "for a step reference (target qd_f, step s = qd_f - q_0 != 0): "
                  "max(0, max_k sign(s) (q_k - qd_f)) / |s|; NaN for other references"),
    "settling_time": ("s", "for a step reference: the time after which |q_k - qd_f| stays "
                      "within settle_band |s| ((last sample outside + 1) T); NaN when the run "
                      "ends outside the band or the reference is not a step"),
    "peak_coupling": ("law's coupling unit", "largest |coupling_k|, the proxy-to-actuator "
                      "term of the PSMC laws (EPSMC: K_P (p - q) + K_D (p' - q'), q-unit/s^2, "
                      "at most Gamma; PSMC: at most F); NaN for smc, smc-bl, pid and stsmc"),
    "max_abs_u": ("u-unit", "largest absolute input, max_k |u_k|"),
    "b_clamped_fraction": ("-", "share of the samples at which the nominal b_hat was clamped "
                           "away from zero or from the wrong sign"),
    "invalid_samples": ("count", "samples whose measurement was refused (non-finite or out of "
                        "range) and handled by on_invalid"),
    "integrator_failures": ("count", "sample periods whose plant integration reported a "
                            "failure (a Radau iteration that did not converge)"),
    "diverged": ("0 or 1", "1 when the plant state became non-finite; then rmse, "
                 "max_abs_error, iae and tv_u_per_s are inf, overshoot and settling_time NaN"),
}


# the metrics of an n-joint robot's run (proxsmc.robot.joint_metrics): name -> (unit,
# definition, where): "robot" the run's value only, "joint" NAME_i for joint i only (i = 1..n),
# "both" the run's and each joint's
JOINT_METRIC_INFO: dict[str, tuple[str, str, str]] = {
    "rmse": ("rad", "root mean square error over every joint and sample (per joint: its own)",
             "both"),
    "max_abs_error": ("rad", "largest |e_i,k| over the joints and samples", "both"),
    "max_error_norm": ("rad", "largest error norm max_k ||e_k||", "robot"),
    "iae": ("rad s", "sum_k |e_i,k| T (overall: the sum over the joints)", "both"),
    "overshoot": ("-", "for a set point: max(0, max_k sign(s_i) (q_i,k - qd_i)) / |s_i| "
                  "(overall: the largest joint's); NaN for a moving reference", "both"),
    "settling_time": ("s", "for a set point: when |q_i - qd_i| stays within settle_band |s_i| "
                      "(overall: the last joint's); NaN if it never does", "both"),
    "u_rms": ("N m", "root mean square torque of the joint", "joint"),
    "u_peak": ("N m", "largest |u_i,k|", "both"),
    "tv_u": ("N m/s", "total variation of the torque per second, sum_k |u_i,k - u_i,k-1| / "
             "(N T) (overall: the sum): large when the torque chatters", "both"),
    "peak_coupling": ("law's coupling unit", "largest |f_c,i,k| of a proxy law", "joint"),
    "peak_coupling_norm": ("law's coupling unit", "largest ||f_c,k||: at most Gamma with the "
                           "ball proxy", "robot"),
    "saturated_fraction": ("-", "share of the samples with the joint's torque at a limit "
                           "(overall: any joint's)", "both"),
    "tip_max_error": ("m", "largest distance of the end effector from the reference's (arm2)",
                      "robot"),
    "diverged": ("0 or 1", "1 when the state became non-finite", "robot"),
}
JOINT_METRICS = tuple(k for k, v in JOINT_METRIC_INFO.items() if v[2] != "joint")


def is_joint_metric(name: str) -> bool:
    """Whether ``name`` is a robot's metric: one of :data:`JOINT_METRICS`, or a per-joint
    one with its joint's number (``rmse_2``)."""
    if name in JOINT_METRICS:
        return True
    base, _, i = name.rpartition("_")
    info = JOINT_METRIC_INFO.get(base)
    return bool(i.isdigit() and int(i) >= 1 and info is not None and info[2] != "robot")
