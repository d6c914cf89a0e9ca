"""Components as plugins: found by entry point (real ``.dist-info`` folders on ``sys.path``),
listed with their distribution and version, a broken one listed with its error and harmless
to the others, and an engine and app that name none of them."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from lattune_core.components import entries, get_component, registry
from lattune_core.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]

# A component written as a plugin author would: its own module, the paper planner's
# backends borrowed (the registry cares about the record, not where its backends live).
GOOD = """
import numpy as np
from lattune_core.components import Component, CostChannel
from lattune_core.components.paper_mpc import COMPONENT as PAPER

COMPONENT = Component(
    name="{name}",
    summary="a plugin made by the tests",
    weight_names=("k_a", "k_b"),
    p0=np.array([{p0}, 1.0]),
    p_min=np.array([0.1, 0.1]),
    p_max=np.array([10.0, 10.0]),
    held_default=(),
    channels=(CostChannel("d", 1.0, "d", "d", "m"),),
    backends=dict(PAPER.backends),
    default_backend="fast",
    settings=PAPER.settings,
    checks=PAPER.checks,
)
"""


def make_plugin(where: Path, dist: str, version: str, name: str, module: str, source: str) -> None:
    """A real installed distribution: its module and a ``.dist-info`` with its entry point."""
    (where / f"{module}.py").write_text(textwrap.dedent(source))
    info = where / f"{dist.replace('-', '_')}-{version}.dist-info"  # as a wheel names it
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(f"[lattune.components]\n{name} = {module}:COMPONENT\n")


@pytest.fixture
def plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A folder on ``sys.path`` to install plugins into; the registry rescanned around it."""
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.rescan()
    yield tmp_path
    monkeypatch.undo()
    registry.rescan()


def by_name() -> dict[str, registry.Entry]:
    registry.rescan()
    return {e.name: e for e in entries()}


def test_the_built_in_components_are_entry_points_of_the_project() -> None:
    found = by_name()
    for name in ("paper_mpc", "autoware_mpc"):
        assert found[name].component is not None, found[name].error
        assert found[name].distribution == "lattune-tui"
        assert registry.installed(name)


def test_a_plugin_is_found_listed_with_its_version_and_usable(plugins: Path) -> None:
    make_plugin(plugins, "lattune-gains", "2.3.1", "gains", "gains_plugin",
                GOOD.format(name="gains", p0=1.0))  # fmt: skip
    found = by_name()["gains"]
    assert (found.distribution, found.version, found.error) == ("lattune-gains", "2.3.1", None)
    assert get_component("gains").weight_names == ("k_a", "k_b")
    from lattune_tui.listing import component_lines

    lines = component_lines()
    assert "gains  (lattune-gains 2.3.1)" in lines
    assert "    a plugin made by the tests" in lines


def test_a_plugin_that_raises_on_import_is_listed_with_its_error_and_harms_no_other(
    plugins: Path,
) -> None:
    make_plugin(plugins, "lattune-broken", "0.1", "broken", "broken_plugin",
                "raise RuntimeError('the vendor SDK is missing')\n")  # fmt: skip
    found = by_name()
    assert found["broken"].component is None
    assert found["broken"].error == "RuntimeError: the vendor SDK is missing"
    assert found["paper_mpc"].component is not None
    with pytest.raises(ConfigError, match=r"'broken' \(lattune-broken\) cannot load: Runtime"):
        get_component("broken")
    assert "broken" not in registry.names()


def test_two_plugins_with_one_name_are_one_error_naming_both(plugins: Path) -> None:
    make_plugin(plugins, "vendor-a", "1.0", "twin", "twin_a", GOOD.format(name="twin", p0=1.0))
    make_plugin(plugins, "vendor-b", "4.2", "twin", "twin_b", GOOD.format(name="twin", p0=2.0))
    error = by_name()["twin"].error or ""
    assert error.startswith("two plugins name 'twin': ")
    assert "vendor-a 1.0 (twin_a:COMPONENT)" in error and "vendor-b 4.2 (twin_b:COMPONENT)" in error
    with pytest.raises(ConfigError, match="two plugins name 'twin'"):
        get_component("twin")


def test_a_plugin_whose_start_values_leave_its_bounds_is_refused_saying_which(
    plugins: Path,
) -> None:
    make_plugin(plugins, "lattune-off", "1.0", "off", "off_plugin",
                GOOD.format(name="off", p0=50.0))  # fmt: skip
    error = by_name()["off"].error or ""
    assert "its start values disagree with its bounds: k_a = 50 outside [0.1, 10]" in error


def test_a_plugin_named_otherwise_than_its_entry_point_is_refused(plugins: Path) -> None:
    make_plugin(plugins, "lattune-alias", "1.0", "alias", "alias_plugin",
                GOOD.format(name="other", p0=1.0))  # fmt: skip
    assert by_name()["alias"].error == (
        "alias_plugin:COMPONENT names itself 'other', its entry point 'alias'"
    )


def test_the_cli_lists_a_broken_plugin_and_still_works(tmp_path: Path) -> None:
    make_plugin(tmp_path, "lattune-broken", "0.1", "broken", "broken_plugin",
                "import a_module_that_is_not_there\n")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-m", "lattune_tui", "--list-components"],
        capture_output=True, text=True, env=env, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "broken  (lattune-broken 0.1)" in done.stdout
    assert "cannot load: ModuleNotFoundError: No module named 'a_module_that_is_not_there'" in (
        done.stdout
    )
    assert "paper_mpc  (lattune-tui" in done.stdout


# The names a module outside components/ must not use: the components' names and what
# each exports of its own (weights, defaults, settings types).
COMPONENT_NAMES = re.compile(r"\b(paper_mpc|autoware_mpc)\b")
COMPONENT_IMPORTS = re.compile(r"^\s*(from|import)\s+[\w.]*components\.(paper_mpc|autoware_mpc)")


def host_modules() -> list[Path]:
    """The engine outside ``components/`` and the app: the host, which knows no component."""
    core = ROOT / "core" / "lattune_core"
    engine = [
        p for p in core.rglob("*.py")
        if "components" not in p.relative_to(core).parts[:1] and "proto" not in p.parts
    ]  # fmt: skip
    return sorted(engine + list((ROOT / "lattune_tui").rglob("*.py")))


def test_no_module_outside_components_names_a_component_or_imports_one() -> None:
    offenders = []
    for path in host_modules():
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            if COMPONENT_NAMES.search(line) or COMPONENT_IMPORTS.search(line):
                offenders.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert offenders == []
    registry_module = ROOT / "core/lattune_core/components/registry.py"
    assert 'DEFAULT_COMPONENT = "paper_mpc"' in registry_module.read_text()


def test_the_guard_finds_a_host_module_that_names_a_component(tmp_path: Path) -> None:
    """The check above can fail: a line as the old set-up screen had it is caught."""
    line = 'planner.display = config.component == "paper_mpc"'
    assert COMPONENT_NAMES.search(line)
    assert COMPONENT_IMPORTS.search("from lattune_core.components.autoware_mpc.port import X")
    assert not COMPONENT_NAMES.search("from lattune_core.components import get_component")


def test_the_app_starts_and_sets_up_beside_a_broken_plugin(plugins: Path, tmp_path: Path) -> None:
    """A plugin that raises on import breaks nothing else: the app opens a log and its set-up
    offers the components that load (the broken one is listed, with its error, by
    --list-components)."""
    from lattune_tui.widgets.model_form import ModelForm

    from pilot_helpers import SAMPLES, make_app, open_setup, sync

    make_plugin(plugins, "lattune-broken", "0.1", "broken", "broken_plugin",
                "raise RuntimeError('the vendor SDK is missing')\n")  # fmt: skip
    registry.rescan()

    @sync
    async def drive() -> None:
        app = make_app(tmp_path, SAMPLES / "planted.mcap")
        async with app.run_test(size=(80, 24)) as pilot:
            setup = await open_setup(pilot)
            options = setup.query_one(ModelForm).query_one("#component")._options
            offered = {str(value) for _, value in options}
            assert {"paper_mpc", "autoware_mpc"} <= offered and "broken" not in offered

    drive()
