"""Tuners as plugins: found by entry point (group ``lattune.tuners``, real ``.dist-info``
folders on ``sys.path``), listed with their distribution, a broken one harmless to the
others, and each marked, with the reason, where the chosen component cannot give it what
it needs (the ukf's one-step function)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import textwrap
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest
from textual.widgets import Static

from lattune_core import TuningProblem, available_tuners, tune
from lattune_core.components import get_component, register, resolve, unregister
from lattune_core.components.paper_mpc import COMPONENT as PAPER
from lattune_core.components.paper_mpc import fast
from lattune_core.errors import ConfigError
from lattune_core.tuners import BUILT_IN
from lattune_core.tuners import registry as tuner_registry
from lattune_core.tuners.registry import fit
from lattune_core.tuning import TUNERS, Needs, Status, register_tuner
from lattune_tui.listing import tuner_lines

from conftest import SAMPLES
from pilot_helpers import choose, make_app, open_setup, sync, until

ROOT = Path(__file__).resolve().parents[1]

# A tuner written as a plugin author would: coordinate steps of ±0.2 in q, the best kept.
STEPPER = """
from dataclasses import dataclass

import numpy as np
from lattune_core.tuning import Needs, Status, TunerSpec


@dataclass(frozen=True)
class Options:
    passes: int = 1


def run(session, opts):
    q = session.q0.copy()
    for _ in range(opts.passes):
        for i in range(session.dim):
            steps = [q + d * np.eye(session.dim)[i] for d in (0.2, -0.2)]
            costs = session.costs(steps)
            if costs.min() < session.cost(q):
                q = steps[int(np.argmin(costs))]
            session.report(session.cost(q), q)
    return Status.DONE, "stepped", {{}}


TUNER = TunerSpec("{name}", "coordinate steps, a plugin made by the tests", Options, run, Needs())
"""


def make_tuner_plugin(where: Path, dist: str, version: str, name: str, source: str) -> None:
    """A real installed distribution with one entry point of the group lattune.tuners."""
    module = f"{name}_tuner"
    (where / f"{module}.py").write_text(textwrap.dedent(source))
    info = where / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(f"[lattune.tuners]\n{name} = {module}:TUNER\n")


@pytest.fixture
def plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A folder on ``sys.path`` to install tuner plugins into; the registry rescanned."""
    monkeypatch.syspath_prepend(str(tmp_path))
    tuner_registry.rescan()
    yield tmp_path
    monkeypatch.undo()
    tuner_registry.rescan()


NO_STEP = dataclasses.replace(fast.BACKEND, name="plain", step=None, sensitivities=None)
NAME = "stepless_paper"
STEPLESS = dataclasses.replace(
    PAPER, name=NAME, backends={"plain": f"{__name__}:NO_STEP"}, default_backend="plain"
)


@pytest.fixture
def stepless() -> Iterator[None]:
    register(STEPLESS)
    yield
    unregister(NAME)


def test_the_built_in_tuners_are_entry_points_of_both_pyproject_files() -> None:
    tuners = available_tuners()
    for pyproject in (ROOT / "pyproject.toml", ROOT / "core" / "pyproject.toml"):
        group = tomllib.loads(pyproject.read_text())["project"]["entry-points"]["lattune.tuners"]
        assert sorted(group) == sorted(s.name for s in BUILT_IN), pyproject
        for name, target in group.items():
            assert resolve(target, "TUNER") is tuners[name], (pyproject, name)


def test_a_tuner_plugin_is_found_listed_with_its_version_and_tunes(plugins: Path, planted) -> None:
    make_tuner_plugin(
        plugins, "lattune-stepper", "1.2.0", "stepper", STEPPER.format(name="stepper")
    )
    assert "stepper" in available_tuners() and "gd" in available_tuners()
    found = {e.name: e for e in tuner_registry.entries()}["stepper"]
    assert (found.distribution, found.version, found.error) == ("lattune-stepper", "1.2.0", None)
    lines = tuner_lines()
    assert any(
        line.startswith("  stepper") and line.endswith("(lattune-stepper 1.2.0)") for line in lines
    ), lines
    result = tune(TuningProblem(planted), "stepper", explain=False)
    assert result.status == Status.DONE and result.nit == 4  # one report per free weight
    assert result.cost_final <= result.cost_initial


def test_a_broken_tuner_plugin_is_listed_with_its_error_and_harms_no_other(
    plugins: Path,
) -> None:
    make_tuner_plugin(plugins, "lattune-broken", "0.1", "broken",
                      "raise RuntimeError('the solver licence is missing')\n")  # fmt: skip
    make_tuner_plugin(plugins, "lattune-alias", "0.3", "alias", STEPPER.format(name="other"))
    found = {e.name: e for e in tuner_registry.entries()}
    assert found["broken"].spec is None
    assert found["broken"].error == "RuntimeError: the solver licence is missing"
    assert found["alias"].error == "alias_tuner:TUNER names itself 'other', its entry point 'alias'"
    assert "broken" not in available_tuners() and "alias" not in available_tuners()
    assert {s.name for s in BUILT_IN} <= set(available_tuners())
    assert "✗ broken cannot load: RuntimeError: the solver licence is missing" in "\n".join(
        tuner_lines()
    )


def test_register_tuner_still_adds_one_at_run_time(planted) -> None:
    options = dataclasses.make_dataclass("Options", [])

    @register_tuner("start_only", "keeps the start weights", options, Needs())
    def run(session, _opts):
        return Status.DONE, "kept", {}

    try:
        assert "start_only" in available_tuners()
        assert any(
            line.startswith("  start_only") and "(registered at run time)" in line
            for line in tuner_lines()
        )
        result = tune(TuningProblem(planted), "start_only", explain=False)
        assert result.message == "kept" and result.cost_final == result.cost_initial
    finally:
        del TUNERS["start_only"]


def test_a_tuner_the_component_cannot_serve_is_marked_and_refused_with_the_reason(
    stepless: None, planted
) -> None:
    tuners = available_tuners()
    reason = fit(tuners["ukf"], STEPLESS).reason
    assert reason == f"it needs a one-step function and a step model, which {NAME} (plain) has not"
    assert fit(tuners["ukf"], PAPER).reason is None
    note = fit(tuners["gd"], STEPLESS).note
    assert fit(tuners["gd"], STEPLESS).reason is None and note.startswith("gradients by finite")
    lines = tuner_lines(NAME)
    assert lines[0] == f"tuners for {NAME} (plain):"
    assert any(line.startswith("✗ ukf") and reason in line for line in lines), lines
    assert any(line.startswith("  gd") and note in line for line in lines), lines
    with pytest.raises(ConfigError, match=rf"ukf cannot tune {NAME} \(plain\): .*; use cmaes, de, "
                       "gd, lm, ml$"):  # fmt: skip
        tune(TuningProblem(planted, component=NAME), "ukf")


def test_the_cli_lists_the_tuners_for_the_chosen_component() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "lattune_tui", "--list-tuners", "--component", "autoware_mpc"],
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    lines = done.stdout.splitlines()
    assert lines[0] == "tuners for autoware_mpc (fast):"
    names = [line[2:].split()[0] for line in lines[1:]]
    assert names == sorted(s.name for s in BUILT_IN)
    ukf = next(line for line in lines if line[2:].startswith("ukf"))
    assert ukf.startswith("✗") and "one-step function" in ukf  # Autoware's MPC has no step model


@pytest.mark.slow
@sync
async def test_the_set_up_marks_a_tuner_the_chosen_component_cannot_run_and_refuses_it(
    tmp_path: Path,
) -> None:
    """Autoware's MPC has no step model: choosing it marks the ukf in the tuner list, the
    help line says why, and the set-up will not make a run of it."""
    app = make_app(tmp_path, SAMPLES / "planted.mcap")
    async with app.run_test(size=(120, 50)) as pilot:
        setup = await open_setup(pilot)
        assert ("ukf", "ukf") in setup.tuner_choices  # the paper planner's: every tuner runs
        await choose(pilot, "#component", "autoware_mpc")
        await until(pilot, lambda: ("ukf ✗", "ukf") in setup.tuner_choices, "ukf marked")
        assert [p for p, _ in setup.tuner_choices if p.endswith("✗")] == ["ukf ✗"]
        await choose(pilot, "#tuner", "ukf")
        reason = fit(available_tuners()["ukf"], get_component("autoware_mpc")).reason
        shown = str(setup.query_one("#tuner-help", Static).render())
        assert f"It cannot run for autoware_mpc: {reason}." in shown
        request, problems = setup.collect()
        assert request is None
        assert f"tuner ukf cannot run for autoware_mpc: {reason}" in problems
        await choose(pilot, "#tuner", "lm")
        assert not any(p.startswith("tuner ") for p in setup.collect()[1])
