"""The engine never imports a UI package, and batch mode never imports Textual."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

UI = ("textual", "rich", "typer", "plotext")


def loaded_modules(code: str) -> set[str]:
    script = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def top_level(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def test_engine_imports_no_ui_package() -> None:
    modules = top_level(
        loaded_modules(
            "import lattune_core, lattune_core.config, lattune_core.export, "
            "lattune_core.io, lattune_core.tuners\n"
            "lattune_core.available_tuners()"
        )
    )
    assert "lattune_core" in modules
    assert not modules & set(UI), modules & set(UI)


def test_no_engine_source_file_imports_a_ui_package() -> None:
    core = Path(__file__).resolve().parents[1] / "core" / "lattune_core"
    offenders = []
    for path in core.rglob("*.py"):
        for line in path.read_text().splitlines():
            words = line.split()
            if len(words) >= 2 and words[0] in ("import", "from") and words[1].split(".")[0] in UI:
                offenders.append(f"{path.name}: {line.strip()}")
    assert not offenders


def test_batch_mode_never_imports_textual(tmp_path: Path, test_track_path: Path) -> None:
    out = tmp_path / "r.json"
    from conftest import fastest_backend

    code = (
        "import sys\nfrom lattune_tui.cli import main\n"
        f"rc = main(['--batch', {str(test_track_path)!r}, '--out', {str(out)!r}, "
        f"'--tuner', 'gd', '--max-iter', '1', '--backend', {fastest_backend()!r}])\n"
        "assert rc == 0, rc"
    )
    modules = top_level(loaded_modules(code))
    assert out.is_file()
    assert "textual" not in modules
    assert "lattune_tui" in modules


HEAVY = ("casadi", "numba", "rosbags", "mcap", "scipy", "cma", "filterpy", "llvmlite")


def test_importing_the_engine_loads_no_solver_compiler_or_log_reader() -> None:
    """``import lattune_core`` and the config (which holds the bag import's settings) load
    none of CasADi, numba, the readers or the tuners' libraries: each loads on first use."""
    for code in (
        "import lattune_core",
        "import lattune_core.config",
        "import lattune_core.io",
        # --batch imports the proposal (for its component check): the actuator fit's
        # scipy.signal was 1.2 s of its start-up, with no fit to run
        "import lattune_core.components.propose",
    ):
        loaded = top_level(loaded_modules(code)) & set(HEAVY)
        assert not loaded, (code, loaded)
    # the registry lists every tuner, with its options, without loading their libraries
    loaded = top_level(loaded_modules("import lattune_core\nlattune_core.available_tuners()"))
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_each_backend_and_reader_loads_its_libraries_when_first_used(test_track_path) -> None:
    casadi = top_level(
        loaded_modules(
            "from lattune_core.components.paper_mpc.planner import reference_planner\n"
            "from lattune_core.components.paper_mpc.settings import PlannerSettings\n"
            "reference_planner(PlannerSettings())"
        )
    )
    assert "casadi" in casadi and "numba" not in casadi
    fast = top_level(loaded_modules("from lattune_core.backends import get_backend\n"
                                    "get_backend('fast', 'paper_mpc')"))  # fmt: skip
    assert "numba" in fast and "casadi" not in fast
    log = top_level(
        loaded_modules(f"from lattune_core.io import load\nload({str(test_track_path)!r})")
    )
    assert "mcap" in log and not log & {"rosbags", "scipy", "casadi", "numba"}


def test_the_lazy_names_are_the_objects_not_their_modules() -> None:
    """``closed_loop`` and ``io.load`` share their modules' names: importing those modules
    later must not put the module where the function was."""
    import types

    import lattune_core.closed_loop
    import lattune_core.io.load
    from lattune_core import closed_loop
    from lattune_core.io import load

    assert not isinstance(closed_loop, types.ModuleType) and callable(closed_loop)
    assert not isinstance(load, types.ModuleType) and callable(load)
    assert lattune_core.__version__ and "tune" in dir(lattune_core)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = lattune_core.nothing


def test_the_version_answers_without_the_engine() -> None:
    modules = loaded_modules("from lattune_tui.cli import main\nmain(['--version'])")
    assert "lattune_tui.cli" in modules and not top_level(modules) & set(HEAVY)
