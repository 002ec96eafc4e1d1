"""Without Optuna (the optional extra proxsmc[tune]): --suggest works, a study is refused
with the install hint before anything is run or created, and proxsmc reproduce leaves its
tuning experiment out with a one-line note.  Optuna is hidden (None in sys.modules), so
these run whether or not it is installed."""

from __future__ import annotations

import sys

import pytest

from proxsmc.cli import main
from proxsmc.reproduce import experiments as E
from proxsmc.reproduce.tuning import left_out


@pytest.fixture
def no_optuna(monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)  # `import optuna` now fails
    with pytest.raises(ModuleNotFoundError):
        import optuna  # noqa: F401


def test_tune_refused_with_install_hint(no_optuna, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["tune", "pma-tracking", "--trials", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "pip install 'proxsmc[tune]'" in err and "Traceback" not in err
    assert not out.exists()  # refused before the folder is made (and before any run)


def test_suggest_needs_no_optuna(no_optuna, capsys):
    assert main(["tune", "--suggest", "pma-tracking"]) == 0
    assert "controller.KP" in capsys.readouterr().out


def test_reproduce_leaves_tuning_out_with_a_note(no_optuna, monkeypatch):
    """run_all runs every other experiment, numbered 1..4, and says once why 5 is missing."""
    ran = []

    def fake(key):
        def run(quick, say, **kw):
            ran.append((key, kw))
            say("running")
            return E.Experiment(key, key)
        return run

    monkeypatch.setattr(E, "RUNNERS", {k: fake(k) for k in E.EXPERIMENTS})
    lines = []
    out = E.run_all(quick=True, progress=lines.append)
    assert [e.key for e in out] == ["tracking", "safety", "robustness", "theorems",
                                       "modelfree", "robot"]
    assert [k for k, _ in ran] == [e.key for e in out]
    notes = [ln for ln in lines if "tuning" in ln]
    assert notes == ["experiment 6 (tuning) skipped (it needs Optuna: pip install "
                     "'proxsmc[tune]')"]
    assert "[6/6] running..." in lines
    assert left_out(0) == "left out (--tune-trials 0)"
