"""Export a controller and its nominal model as dependency-free C99 (``proxsmc export-c``).

:func:`export_c` writes three files into a folder:

- ``PREFIX.h`` -- the ``PREFIX_controller`` struct (parameters ``par``, nominal model
  ``model``, state ``state``, signals of the last step ``sig``) and the three functions
  ``PREFIX_init``, ``PREFIX_reset(q0, qdot0)`` and
  ``PREFIX_step(t, q, qdot, qd, qd_dot, qd_ddot) -> u``;
- ``PREFIX.c`` -- their implementation: no dynamic allocation, no global state, only
  ``<math.h>``;
- ``PREFIX_harness.c`` -- a small ``main`` that reads ``t,q,qdot,qd,qd_dot,qd_ddot`` lines
  on stdin and prints ``u`` and the signals per line (``--bench N`` times the step).

The C functions restate the laws of :mod:`proxsmc.engine` one for one (the templates in
``templates/`` name the law each mirrors); ``tests/test_codegen.py`` compiles them with
``cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic`` and matches the Python controller to
1e-12 (relative) over logged runs of every controller type with every built-in model.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from ..controllers import Controller
from ..params import ParameterError
from .generate import PREFIX_RE, file_names, generate_c

__all__ = ["export_c", "generate_c", "compile_harness", "file_names", "CFLAGS", "PREFIX_RE",
           "write_udp_loop"]

CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")


def export_c(scenario_or_controller, out_dir, *, prefix: str = "psmc") -> list[Path]:
    """Write ``PREFIX.h``, ``PREFIX.c`` and ``PREFIX_harness.c`` into ``out_dir``.

    Parameters
    ----------
    scenario_or_controller : scenario path, shipped example name, Scenario or Controller
        A scenario exports its controller with the scenario's nominal model; a controller
        needs its model set (``controller.with_model(plant)``).
    out_dir : path
        Folder to write into (created if missing; existing files of the same names are
        replaced atomically).
    prefix : str
        C identifier prefix of the types and functions (default ``psmc``).

    Returns
    -------
    list of Path
        The files written: header, source, harness (for a robot, also the joints'
        ``PREFIX_joint.h`` and ``.c``: :mod:`proxsmc.codegen.robot`); for a scenario whose
        velocity is estimated (``[sensor] velocity = "filtered"`` or ``"levant"``) also the
        estimator's ``PREFIX_velocity.h``, ``.c`` and ``_velocity_harness.c``
        (:mod:`proxsmc.codegen.sensor`; a robot's joints share it when their sensors are
        the same, else joint ``i`` has its own, ``PREFIX_ji_velocity.*``).
    """
    from ..simulate import atomic_write

    if isinstance(scenario_or_controller, Controller):
        controller, source = scenario_or_controller, "a proxsmc controller object"
    else:
        from ..scenario import load_scenario

        sc = load_scenario(scenario_or_controller)
        controller, source = sc.controller, f"scenario {sc.source}"
    if not isinstance(scenario_or_controller, Controller) and sc.joints:
        from .robot import generate_robot_c  # an n-joint robot
        from .sensor import generate_sensor_c

        run = sc.run()
        files = generate_robot_c(run, prefix=prefix, source=source)
        estimated = [s for s in run.sensors if s.velocity in ("filtered", "levant")]
        if estimated and all(s == estimated[0] for s in run.sensors):  # one for every joint
            files.update(generate_sensor_c(estimated[0], run.T, prefix=prefix, q_unit="rad",
                                           source=f"{source}, every joint"))
        elif estimated:  # each joint its own estimator
            for i, s in enumerate(run.sensors):
                if s in estimated:
                    files.update(generate_sensor_c(s, run.T, prefix=f"{prefix}_j{i + 1}",
                                                   q_unit="rad",
                                                   source=f"{source}, joint {i + 1}"))
    else:
        files = generate_c(controller, prefix=prefix, source=source)
    if not isinstance(scenario_or_controller, Controller) and not sc.joints and \
            sc.sensor.velocity in ("filtered", "levant"):
        from .sensor import generate_sensor_c

        files.update(generate_sensor_c(sc.sensor, controller.T, prefix=prefix, source=source,
                                       q_unit=sc.plant.units["q"]))
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"output folder '{out}' exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in files.items():
        path = out / name
        atomic_write(path, lambda fh, text=text: fh.write(text))
        paths.append(path)
    return paths


def compile_harness(out_dir, *, prefix: str = "psmc", cc: str | None = None,
                    flags: tuple[str, ...] = CFLAGS) -> Path:
    """Compile ``PREFIX.c`` and ``PREFIX_harness.c`` in ``out_dir`` into ``PREFIX_harness``.

    ``cc`` defaults to ``$CC`` or ``cc``; compiler errors are raised as
    :class:`subprocess.CalledProcessError` with the compiler's output.
    """
    import os

    cc = cc or os.environ.get("CC") or "cc"
    if shutil.which(cc) is None:
        raise FileNotFoundError(f"no C compiler '{cc}' on PATH")
    out = Path(out_dir)
    _, src, harness = file_names(prefix)
    exe = out / f"{prefix}_harness"
    subprocess.run([cc, *flags, str(out / src), str(out / harness), "-lm", "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    return exe


def write_udp_loop(out_dir, *, prefix: str = "psmc") -> Path:
    """Write ``PREFIX_udp.c`` into ``out_dir``: a ``main`` that runs the exported controller
    (``PREFIX.c``, from :func:`export_c`) against a rig over UDP, with the protocol and
    watchdog of ``proxsmc run`` (POSIX sockets; see the file's header)."""
    from .. import __version__
    from ..simulate import atomic_write
    from .generate import _fill

    if not isinstance(prefix, str) or not PREFIX_RE.match(prefix):
        raise ParameterError(f"prefix must be a lower-case C identifier of at most 31 "
                             f"characters (letters, digits, _), got {prefix!r}")
    path = Path(out_dir) / f"{prefix}_udp.c"
    text = _fill("udp_loop.c", {"P": prefix, "version": __version__})
    atomic_write(path, lambda fh: fh.write(text))
    return path
