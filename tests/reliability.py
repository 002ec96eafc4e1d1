"""The reliability figures of a test run, and the hypothesis settings profiles.

The safety, fault and fuzz tests count what they ran (random scenarios, samples checked,
fault cases, bad inputs tried) and what they saw (non-finite or out-of-range outputs,
refused samples, escaped exceptions) in :data:`FIGURES`.  At the end of the session the
figures, the outcome of every test that recorded some and the run's settings are written
to ``build/reliability.json`` (``$PROXSMC_RELIABILITY_JSON`` to put it elsewhere);
``tools/write_reliability.py`` renders ``RELIABILITY.md`` from that file.

Counts are recorded *before* the test asserts on them, so a failing run records what it
saw.  Nothing is written when no test recorded figures (e.g. ``pytest tests/test_laws.py``),
nor by the workers of a parallel run (``pytest -n``, the README's test command): each
worker sees only its share of the tests, so the file comes from a run in one process
(``tools/write_reliability.py`` names the command).

Hypothesis profiles: ``ci`` (default: few examples, derandomized, so CI is reproducible)
and ``thorough`` (many more examples, random), chosen with
``PROXSMC_HYPOTHESIS_PROFILE=thorough``.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import hypothesis
import pytest
from hypothesis import HealthCheck, settings

PROFILE_ENV = "PROXSMC_HYPOTHESIS_PROFILE"
JSON_ENV = "PROXSMC_RELIABILITY_JSON"
# max_examples per property in each profile; a test may scale it (see examples())
PROFILES = {"ci": 50, "thorough": 1000}
_HEALTH = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]

settings.register_profile("ci", max_examples=PROFILES["ci"], deadline=None, derandomize=True,
                          database=None, print_blob=True, suppress_health_check=_HEALTH)
settings.register_profile("thorough", max_examples=PROFILES["thorough"], deadline=None,
                          print_blob=True, suppress_health_check=_HEALTH)
PROFILE = os.environ.get(PROFILE_ENV, "ci")
if PROFILE not in PROFILES:
    raise pytest.UsageError(f"{PROFILE_ENV}={PROFILE!r}: known profiles are "
                            f"{', '.join(PROFILES)}")
settings.load_profile(PROFILE)


def examples(scale: float = 1.0) -> settings:
    """Settings of a property: the profile's max_examples times ``scale``."""
    return settings(max_examples=max(1, int(round(PROFILES[PROFILE] * scale))))


class Figures:
    """Counters by figure name: sums (``add``) and maxima (``peak``)."""

    def __init__(self):
        self.sums: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(int))
        self.peaks: dict[str, dict[str, float]] = defaultdict(dict)
        self.tests: dict[str, set[str]] = defaultdict(set)

    def add(self, name: str, **counts) -> None:
        """Add ``counts`` (numbers) to figure ``name``."""
        for key, value in counts.items():
            self.sums[name][key] += value
        self.tests[name].add(os.environ.get("PYTEST_CURRENT_TEST", "").split(" ")[0])

    def peak(self, name: str, **values) -> None:
        """Keep the largest of each value seen under figure ``name``."""
        for key, value in values.items():
            old = self.peaks[name].get(key)
            self.peaks[name][key] = value if old is None else max(old, value)

    def __bool__(self):
        return bool(self.sums) or bool(self.peaks)

    def as_dict(self) -> dict:
        names = sorted(set(self.sums) | set(self.peaks))
        return {n: {"counts": dict(self.sums.get(n, {})), "peaks": dict(self.peaks.get(n, {})),
                    "tests": sorted(t for t in self.tests.get(n, ()) if t)} for n in names}


FIGURES = Figures()


def _git_commit(root: Path) -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")


class _Plugin:
    """Registered by :func:`reliability_session`: outcomes of the recording tests, JSON."""

    def __init__(self, config):
        self.config = config
        self.outcomes: dict[str, str] = {}
        self.start = time.monotonic()

    def pytest_runtest_logreport(self, report):
        if report.when == "call":
            outcome = report.outcome
        elif report.outcome == "failed":
            outcome = "error"  # in setup or teardown
        elif report.outcome == "skipped":
            outcome = "skipped"
        else:
            return
        reason = None
        if hasattr(report, "wasxfail"):  # an expected failure: 'skipped' + wasxfail
            outcome = "xpassed" if report.outcome == "passed" else "xfailed"
            reason = report.wasxfail
        if self.outcomes.get(report.nodeid, {"outcome": "passed"})["outcome"] == "passed":
            self.outcomes[report.nodeid] = {"outcome": outcome, "reason": reason}

    def pytest_sessionfinish(self, session, exitstatus):
        if not FIGURES or os.environ.get("PYTEST_XDIST_WORKER"):
            return
        root = Path(self.config.rootpath)
        path = Path(os.environ.get(JSON_ENV) or root / "build" / "reliability.json")
        import proxsmc

        recording = {t for fig in FIGURES.as_dict().values() for t in fig["tests"]}
        modules = {t.split("::")[0] for t in recording}
        outcomes = {k: v for k, v in sorted(self.outcomes.items())
                    if k.split("::")[0] in modules}
        doc = {
            "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "command": "pytest " + " ".join(self.config.invocation_params.args),
            "profile": PROFILE,
            "engine": os.environ.get("PROXSMC_ENGINE", "auto"),  # proxsmc.engine.tier's choice
            "max_examples": PROFILES[PROFILE],
            "exitstatus": int(exitstatus),
            "wall_s": round(time.monotonic() - self.start, 1),
            "proxsmc": proxsmc.__version__,
            "hypothesis": hypothesis.__version__,
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "commit": _git_commit(root),
            "outcomes": outcomes,
            "figures": FIGURES.as_dict(),
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
        os.replace(tmp, path)


@pytest.fixture(scope="session", autouse=True)
def reliability_session(request):
    """Register the recording plugin once per session (import this into a test module)."""
    pm = request.config.pluginmanager
    if pm.get_plugin("proxsmc-reliability") is None:
        pm.register(_Plugin(request.config), "proxsmc-reliability")
    yield
