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
