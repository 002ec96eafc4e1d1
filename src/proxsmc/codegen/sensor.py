"""Export a scenario's velocity estimator (``[sensor] velocity``) as dependency-free C99.

:func:`generate_sensor_c` fills ``templates/sensor_velocity.h``, ``sensor_velocity.c`` and
``sensor_harness.c``: the C restatement of :mod:`proxsmc.engine.sensors` for one sensor and
sample period, its parameters written as exact literals from ``Sensor.to_array(T)``.  The
struct fields are read from the Python layouts (``SP_*``, ``SS_*``), so a layout change
cannot pass unnoticed.  ``tests/test_sensors.py`` compiles the files and matches the Python
estimator to 1e-12 on noisy positions with dropouts.
"""

from __future__ import annotations

from pathlib import Path

from ..engine import sensors as S
from ..params import ParameterError
from ..sensors import Sensor
from .generate import PREFIX_RE, _field_lines, _fill, c_double

__all__ = ["generate_sensor_c", "export_sensor_c", "sensor_file_names"]

PARAM_FIELDS = {S.SP_B0: ("b0", "filter numerator b0 [-]"),
                S.SP_B1: ("b1", "filter numerator b1 [-]"),
                S.SP_B2: ("b2", "filter numerator b2 [-]"),
                S.SP_A1: ("a1", "filter denominator a1 [-]"),
                S.SP_A2: ("a2", "filter denominator a2 [-]"),
                S.SP_L: ("L", "Levant: bound of |q''| [q-unit/s^2]"),
                S.SP_LAM0: ("lam0", "Levant: gain lambda_0 [-]"),
                S.SP_LAM1: ("lam1", "Levant: gain lambda_1 [-]")}
STATE_FIELDS = {S.SS_QLAST: ("q_last", "last valid position [q-unit] (NaN: none yet)"),
                S.SS_GAP: ("gap", "sample periods since it [-]"),
                S.SS_D1: ("d1", "difference d_{k-1} [q-unit/s]"),
                S.SS_D2: ("d2", "difference d_{k-2} [q-unit/s]"),
                S.SS_Y1: ("y1", "filter output y_{k-1} [q-unit/s]"),
                S.SS_Y2: ("y2", "filter output y_{k-2} [q-unit/s]"),
                S.SS_Z0: ("z0", "Levant: position estimate [q-unit]"),
                S.SS_Z1: ("z1", "Levant: velocity estimate [q-unit/s]")}


def sensor_file_names(prefix: str) -> tuple[str, str, str]:
    """(header, source, harness) file names of the velocity estimator for ``prefix``."""
    return f"{prefix}_velocity.h", f"{prefix}_velocity.c", f"{prefix}_velocity_harness.c"


def _check_layouts():
    if sorted(PARAM_FIELDS) != list(range(S.N_SPARAM)) or sorted(STATE_FIELDS) != list(
            range(S.N_SSTATE)):
        raise RuntimeError("proxsmc.codegen.sensor is out of date: the sensor vectors changed")


def generate_sensor_c(sensor: Sensor, T: float, *, prefix: str = "psmc", q_unit: str = "q-unit",
                      source: str = "a proxsmc sensor") -> dict[str, str]:
    """The C files of ``sensor``'s velocity estimator at sample period ``T`` [s]:
    {file name: text}."""
    from .. import __version__

    _check_layouts()
    if not isinstance(sensor, Sensor):
        raise ParameterError(f"sensor must be a proxsmc Sensor, got {type(sensor).__name__}")
    if not isinstance(prefix, str) or not PREFIX_RE.match(prefix):
        raise ParameterError(f"prefix must be a lower-case C identifier of at most 31 "
                             f"characters (letters, digits, _), got {prefix!r}")
    sp = sensor.to_array(T)
    params = [PARAM_FIELDS[i] for i in range(S.N_SPARAM)]
    states = [STATE_FIELDS[i] for i in range(S.N_SSTATE)]
    detail = sensor.estimator.describe(sensor)
    values = {
        "P": prefix, "GUARD": f"{prefix.upper()}_VELOCITY_H", "version": __version__,
        "source": source.replace("*/", "* /"), "q_unit": q_unit, "T": f"{T:g}",
        "T_literal": c_double(T), "mode": str(sensor.mode),
        "mode_name": f"velocity = '{sensor.velocity}'{detail}",
        "param_fields": _field_lines(params),
        "state_fields": _field_lines(states),
        "init_params": "\n".join(f"    e->par.{n} = {c_double(sp[i])};"
                                 for i, (n, _) in enumerate(params)),
        "zero_state": "\n".join(f"    e->state.{n} = 0.0;" for n, _ in states),
    }
    header, src, harness = sensor_file_names(prefix)
    return {header: _fill("sensor_velocity.h", values), src: _fill("sensor_velocity.c", values),
            harness: _fill("sensor_harness.c", values)}


def export_sensor_c(scenario, out_dir, *, prefix: str = "psmc") -> list[Path]:
    """Write the velocity estimator of a scenario (path, shipped name or Scenario) into
    ``out_dir``; returns the files written (header, source, harness)."""
    from ..scenario import load_scenario
    from ..simulate import atomic_write

    sc = load_scenario(scenario)
    run = sc.run()
    files = generate_sensor_c(run.sensor, run.T, prefix=prefix, q_unit=run.plant.units["q"],
                              source=f"scenario {sc.source}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in files.items():
        atomic_write(out / name, lambda fh, text=text: fh.write(text))
        paths.append(out / name)
    return paths
