"""Every registered control law is reachable from every command that takes a law.

A new law has to be known in several places: its class in ``proxsmc.CONTROLLERS``, default
gains for ``compare``, a starting rule for ``tune --suggest``, and a C template for
``export-c``. The last law added, ``stsmc``, was missing from compare and from tune
--suggest (issue 19). This test walks the registry, so a law added to it without the rest
fails here. For each law and for a plant that has default gains for it, it runs:

- ``simulate``;
- a small ``sweep``;
- ``compare`` (by name);
- ``tune --suggest``;
- ``export-c``.

Each must succeed, or, for ``export-c`` only, refuse with exit 2 and a message that names
the law.
"""

from __future__ import annotations

import json

import pytest

from proxsmc import CONTROLLERS, load_scenario
from proxsmc.cli import main
from proxsmc.cli.compare import DEFAULT_GAINS
from proxsmc.tuning.guidelines import RULES

pytestmark = pytest.mark.filterwarnings("ignore::proxsmc.RangeWarning")
LAWS = sorted(CONTROLLERS)


def _scenario_file(tmp_path, law: str):
    """pma-tracking, 0.3 s, with ``law`` and its default PMA gains, as a TOML file."""
    sc = load_scenario("pma-tracking").with_values({"simulation.duration": 0.3})
    gains = dict(DEFAULT_GAINS["pma"][law])
    sc = sc.with_controller(law, T=sc.run().controller.T, **gains)
    path = tmp_path / f"{law}.toml"
    path.write_text(sc.to_toml())
    return path


def test_every_registered_law_has_compare_gains_and_a_tuning_rule():
    """What a law needs besides its class, for the commands below to reach it."""
    for law in LAWS:
        assert law in DEFAULT_GAINS["pma"], f"compare: no default PMA gains for '{law}'"
        assert law in RULES, f"tune --suggest: no starting rule for '{law}'"


@pytest.mark.parametrize("law", LAWS)
def test_a_registered_law_runs_through_every_command(law, tmp_path, capsys):
    path = _scenario_file(tmp_path, law)
    # simulate
    assert main(["simulate", str(path), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["diverged"] == 0.0
    # sweep
    assert main(["sweep", str(path), "--vary", "plant.mass=uniform:9.8:10.2", "--samples", "3",
                 "--seed", "0", "--no-figures", "--quiet", "--out", str(tmp_path / "sw")]) == 0
    assert (tmp_path / "sw" / "runs.parquet").exists()
    # compare, by name (the law next to epsmc, or alone if it is epsmc)
    names = law if law == "epsmc" else f"epsmc,{law}"
    assert main(["compare", str(path), "--controllers", names, "--out",
                 str(tmp_path / "cmp")]) == 0
    out = capsys.readouterr().out
    assert law in out
    # tune --suggest
    assert main(["tune", str(path), "--suggest"]) == 0
    assert "controller." in capsys.readouterr().out
    # export-c: C for the law, or a refusal that names it
    rc = main(["export-c", str(path), "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    if rc == 0:
        assert (tmp_path / "c" / "psmc.c").exists()
    else:
        assert rc == 2 and law in err, err


# -- a law declared in this file alone ---------------------------------------------------------
# Everything proxsmc needs of a control law is on its class (the descriptor): its gains and
# their place in the parameter vector, its compiled law, its default gains for compare, its
# tuning rule.  This throwaway law is declared here, in the test file, and nowhere else; once
# registered it must be reachable from every command, and export-c, for which it declares no
# C template, must refuse it by name.
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

import proxsmc  # noqa: E402
from proxsmc._jit import jit  # noqa: E402
from proxsmc.controllers import (  # noqa: E402
    ModelBased,
    register_controller,
    unregister_controller,
)
from proxsmc.engine import controllers as LC  # noqa: E402
from proxsmc.engine import tier  # noqa: E402
from proxsmc.params import param  # noqa: E402

PD_KP = LC.N_HEADER  # the law's gains in the parameter vector (its law area)
PD_KD = LC.N_HEADER + 1


@jit(inline=True)
def _pd_law(t, q, v, qd, qd_d, qd_dd, fh, bh, c, s, sig):
    """Feedback linearization with a PD: u = (qd'' - f_hat + KP (qd - q) + KD (qd' - q')) / b."""
    return (qd_dd - fh + c[PD_KP] * (qd - q) + c[PD_KD] * (qd_d - v)) / bh


@dataclass(frozen=True, kw_only=True, eq=False)
class ThrowawayPD(ModelBased):
    """A computed-torque PD: a throwaway law of this test."""

    type_name = "throwaway-pd"
    gains = {"KP": PD_KP, "KD": PD_KD}
    law = _pd_law
    default_gains = {"pma": {"KP": 40000.0, "KD": 400.0}}

    KP: float = param("1/s^2", "proportional gain", lo=0.0)
    KD: float = param("1/s", "derivative gain", lo=0.0)

    @staticmethod
    def tuning_rule(b, controller):
        return {"KP": b.band(lambda w: w * w, "K_P = w_c^2"),
                "KD": b.band(lambda w: 2.0 * w, "K_D = 2 w_c")}


@pytest.fixture
def throwaway():
    register_controller(ThrowawayPD)
    try:
        yield ThrowawayPD
    finally:
        unregister_controller(ThrowawayPD.type_name)


def test_a_law_declared_in_one_file_is_reachable_from_every_command(throwaway, tmp_path, capsys,
                                                                     monkeypatch):
    law = throwaway.type_name
    assert law in proxsmc.CONTROLLERS and law in DEFAULT_GAINS["pma"] and law in RULES
    assert throwaway.ctype not in (c.ctype for c in proxsmc.CONTROLLERS.values()
                                   if c is not throwaway)
    path = _scenario_file(tmp_path, law)
    sc = proxsmc.load_scenario(path)
    # simulate: compiled (a kernel of its own, keyed by this file's source) and interpreted,
    # the same bits, and the law does its job (tracking within 5 % of the reference's swing;
    # 2.5 % here: the model-plant mismatch of pma-tracking leaves a steady offset)
    runs = {}
    for mode in ("compiled", "python"):
        monkeypatch.setattr(tier, "MODE", mode)
        runs[mode] = proxsmc.simulate(sc)
    monkeypatch.setattr(tier, "MODE", "auto")
    for col in ("q", "u", "p", "f_hat"):
        assert np.array_equal(runs["compiled"][col], runs["python"][col], equal_nan=True), col
    res = runs["compiled"]
    swing = np.ptp(res["qd"])
    assert np.sqrt(np.mean((res["q"] - res["qd"])[100:] ** 2)) < 0.05 * swing
    assert np.all(np.isnan(res["coupling"]))  # (no proxy: the law sets no coupling signal)
    # the CLI, as a user would reach it
    assert main(["simulate", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["diverged"] == 0.0
    assert main(["sweep", str(path), "--vary", "plant.mass=uniform:9.8:10.2", "--samples", "3",
                 "--seed", "0", "--no-figures", "--quiet", "--out", str(tmp_path / "sw")]) == 0
    assert main(["compare", str(path), "--controllers",
                 f"epsmc,{law}", "--out", str(tmp_path / "cmp")]) == 0
    assert law in capsys.readouterr().out
    assert main(["tune", str(path), "--suggest"]) == 0
    out = capsys.readouterr().out
    assert "controller.KP" in out and "K_D = 2 w_c" in out
    assert main(["export-c", str(path), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert law in err and "no C template" in err and "Traceback" not in err


def test_a_registered_law_is_refused_where_its_descriptor_is_wrong():
    @dataclass(frozen=True, kw_only=True, eq=False)
    class NoLaw(ModelBased):
        type_name = "no-law"

    with pytest.raises(proxsmc.ParameterError, match="no compiled law"):
        register_controller(NoLaw)

    @dataclass(frozen=True, kw_only=True, eq=False)
    class OutOfPlace(ModelBased):
        type_name = "out-of-place"
        law = _pd_law
        gains = {"KP": 0}  # the header's T: not the law's area

    with pytest.raises(proxsmc.ParameterError, match="indices"):
        register_controller(OutOfPlace)

    @dataclass(frozen=True, kw_only=True, eq=False)
    class Clash(ModelBased):
        type_name = "epsmc"
        law = _pd_law

    with pytest.raises(proxsmc.ParameterError, match="already registered"):
        register_controller(Clash)
    with pytest.raises(proxsmc.ParameterError, match="stays registered"):
        unregister_controller("epsmc")
    assert sorted(proxsmc.CONTROLLERS) == LAWS
