"""Export an n-joint robot's controller as C99: each joint's scalar controller, the model
term, the ball proxy and the torque limits (``proxsmc export-c`` of a robot scenario).

The files: ``PREFIX_joint.h`` / ``.c``, the scalar controller of the law on a joint's
double integrator (:func:`proxsmc.codegen.generate_c` of the joint's controller with its
unit model); ``PREFIX.h`` / ``.c``, the robot (:data:`proxsmc.engine.joints.joint_loop`'s
controller side: one joint controller per joint with its own parameter values, the
nominal model term of the plant's C template, the ball's bounds, the limits);
``PREFIX_harness.c``, a driver reading samples on stdin.  ``tests/test_joints.py`` compiles
them and matches the Python loop's torques to 1e-12 over logged runs.
"""

from __future__ import annotations

from ..params import ParameterError, field_specs
from .generate import PREFIX_RE, _fill, _param_fields, c_double, generate_c

__all__ = ["generate_robot_c", "ROBOT_C_MODELS"]

# joint plant type -> its C template of the model term (proxsmc.plants.joints)
ROBOT_C_MODELS = {"arm2": "joints_arm2.c"}



def generate_robot_c(run, *, prefix: str = "psmc", source: str = "a proxsmc robot"
                     ) -> dict[str, str]:
    """The C files of a :class:`proxsmc.robot.JointRun`'s controller: {file name: text}."""
    from .. import __version__

    if not isinstance(prefix, str) or not PREFIX_RE.match(prefix) or len(prefix) > 25:
        raise ParameterError(f"prefix must be a lower-case C identifier of at most 25 "
                             f"characters for a robot (its joints' prefix adds '_joint'), got "
                             f"{prefix!r}")
    template = ROBOT_C_MODELS.get(run.model.type_name)
    if template is None:
        raise ParameterError(f"robot type '{run.model.type_name}' cannot be exported to C: "
                             f"its model term has no C template (those that have: "
                             f"{', '.join(ROBOT_C_MODELS)}); a URDF robot's is Pinocchio's")
    law = run.law
    joint = f"{prefix}_joint"
    first = run.controllers[0]
    files = generate_c(first, prefix=joint, source=f"{source}, one joint")
    C = run.controller_arrays()
    pfields = _param_fields(first)
    init_joints = []
    for i in range(run.n):
        init_joints += [f"    r->joint[{i}].par.{name} = {c_double(C[i, idx])};"
                        for name, idx, _, _ in pfields]
    mspecs = field_specs(type(run.model))
    layout = run.model.layout
    m = run.model.to_array()
    lo, hi = run.plant.limits
    # the gain that is the coupling's bound (the ball's radius, each joint's box)
    bound_field = next((g for g, i in law.gains.items() if i == law.proxy_bound), None)
    ball = run.proxy == "ball"
    if ball and "gap" not in (law.c_export or {}):
        raise ParameterError(f"export-c: the ball proxy of '{law.type_name}' has no C form "
                             "(its descriptor's c_export has no 'gap')")
    if bound_field is None:
        joint_call = (f"        r->a[i] = {joint}_step(&r->joint[i], t, q[i], qdot[i], qd[i], "
                      "qd_dot[i], qd_ddot[i]);")
        bounds_code, gap_code = "    (void)bound;", ""
    else:
        joint_call = "\n".join([
            f"        double keep = r->joint[i].par.{bound_field};",
            f"        r->joint[i].par.{bound_field} = bound[i];",
            f"        r->a[i] = {joint}_step(&r->joint[i], t, q[i], qdot[i], qd[i], "
            "qd_dot[i], qd_ddot[i]);",
            f"        r->joint[i].par.{bound_field} = keep;"])
        if ball:
            bounds_code = f"    {prefix}_ball_bounds(r, q, qdot, qd, qd_dot, qd_ddot, bound);"
            gap_code = _fill("joints_gap.c", {"P": prefix, "J": joint, "law": law.type_name,
                                              "gap_body": law.c_export["gap"],
                                              "bound_field": bound_field})
        else:
            bounds_code = (f"    for (i = 0; i < {prefix}_N; i++) {{\n        bound[i] = "
                           f"r->joint[i].par.{bound_field};\n    }}")
            gap_code = ""
    torque_code = (f"    {prefix}_model_torque(&r->model, r->q_held, r->qdot_held, r->a, u);"
                   if run.through_model else
                   f"    for (i = 0; i < {prefix}_N; i++) {{\n        u[i] = r->a[i];\n    }}")
    values = {
        "P": prefix, "J": joint, "GUARD": f"{prefix.upper()}_H", "version": __version__,
        "source": source.replace("*/", "* /"), "ctype": law.type_name, "n": str(run.n),
        "rtype": run.model.type_name, "proxy": run.proxy, "T": f"{run.T:g}",
        "model_note": "" if run.through_model else " (not used: this law's output is a torque)",
        "model_fields": "\n".join(f"    double {k}; /* {mspecs[k]['doc']} "
                                  f"[{mspecs[k]['unit']}] */" for k in layout),
        "model_code": _fill(template, {"P": prefix}) if run.through_model else "",
        "gap_code": gap_code,
        "init_joints": "\n".join(init_joints),
        "init_model": "\n".join(f"    r->model.{k} = {c_double(m[i])};"
                                for i, k in enumerate(layout)),
        "init_limits": "\n".join(f"    r->u_min[{i}] = {c_double(lo[i])};\n"
                                 f"    r->u_max[{i}] = {c_double(hi[i])};"
                                 for i in range(run.n)),
        "bounds_code": bounds_code, "joint_call": joint_call, "torque_code": torque_code,
    }
    files[f"{prefix}.h"] = _fill("robot.h", values)
    files[f"{prefix}.c"] = _fill("robot.c", values)
    files[f"{prefix}_harness.c"] = _fill("robot_harness.c", values)
    del files[f"{joint}_harness.c"]
    return files
