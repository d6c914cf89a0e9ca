"""The repository installs like a tool: the root wheel carries the app and the engine.

The wheel is built from the working tree without build isolation (the test
environment's setuptools, no download) and installed with ``--no-deps
--no-index`` into a fresh virtual environment, so nothing touches the network.
The fresh environment gets the dependencies (numpy, textual, …) through one
``.pth`` file naming the test environment's site-packages: a ``.pth`` line only
appends that directory to ``sys.path``, it does not run the ``.pth`` files in it,
so the editable install of this checkout stays invisible and ``lattune_tui`` and
``lattune_core`` can only come from the wheel (the test checks where they load from).
"""

from __future__ import annotations

import site
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from lattune_core.components.apollo_lqr import param_file as APOLLO_FILE
from lattune_core.components.autoware_mpc import param_file as AUTOWARE_FILE

from conftest import ROOT


def build_wheel(source: Path, out: Path) -> Path:
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-w",
            str(out),
            str(source),
        ],
        check=True,
        capture_output=True,
        cwd=out,
    )
    (wheel,) = out.glob("*.whl")
    return wheel


@pytest.fixture(scope="module")
def root_wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_wheel(ROOT, tmp_path_factory.mktemp("wheel"))


def test_the_root_wheel_ships_the_app_and_the_whole_engine(root_wheel) -> None:
    names = set(zipfile.ZipFile(root_wheel).namelist())
    engine = {
        f"lattune_core/{path.relative_to(ROOT / 'core' / 'lattune_core').as_posix()}"
        for path in (ROOT / "core" / "lattune_core").rglob("*.py")
    }
    assert engine <= names  # every module and subpackage of the engine
    assert {"lattune_tui/app.py", "lattune_tui/app.tcss", "lattune_tui/screens/history.py"} <= names
    # the components' shipped files, an export's template when no params file was given
    for fmt in (AUTOWARE_FILE, APOLLO_FILE):
        shipped = fmt.DEFAULTS.relative_to(ROOT / "core").as_posix()
        assert shipped in names and zipfile.ZipFile(root_wheel).read(shipped) == (
            fmt.DEFAULTS.read_bytes()  # the file itself, not the link in the source tree
        )


def test_the_engine_alone_still_installs_without_the_app(tmp_path) -> None:
    names = zipfile.ZipFile(build_wheel(ROOT / "core", tmp_path)).namelist()
    assert any(n.startswith("lattune_core/") for n in names)
    assert not any(n.startswith("lattune_tui/") for n in names)


def test_the_app_declares_every_dependency_of_the_engine_it_ships() -> None:
    def requirements(pyproject: Path) -> set[str]:
        return set(tomllib.loads(pyproject.read_text())["project"]["dependencies"])

    assert requirements(ROOT / "core" / "pyproject.toml") <= requirements(ROOT / "pyproject.toml")


def test_the_app_offers_the_engines_dask_extra_and_tests_with_it() -> None:
    def extras(pyproject: Path) -> dict[str, list[str]]:
        return tomllib.loads(pyproject.read_text())["project"]["optional-dependencies"]

    engine, app = extras(ROOT / "core" / "pyproject.toml"), extras(ROOT / "pyproject.toml")
    assert app["dask"] == engine["dask"] and set(engine["dask"]) <= set(app["test"])
    # the same for the autoware extra (OSQP for the Autoware MPC's osqp solver)
    assert app["autoware"] == engine["autoware"] and set(engine["autoware"]) <= set(app["test"])


def test_lattune_tui_runs_from_the_wheel_in_a_clean_venv(root_wheel, tmp_path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [python, "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(root_wheel)],
        check=True,
        capture_output=True,
    )
    venv_site = Path(
        subprocess.run(
            [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    (venv_site / "dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    version = subprocess.run(
        [venv / "bin" / "lattune-tui", "--version"],
        check=True,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert version.stdout.strip() == "lattune-tui 0.1.0"
    where = subprocess.run(
        [
            python,
            "-c",
            "import lattune_core, lattune_tui; print(lattune_core.__file__); "
            "print(lattune_tui.__file__)",
        ],
        check=True,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert all(Path(line).is_relative_to(venv) for line in where.stdout.split())


WITHOUT_PROTOBUF = """
import sys
sys.modules["google"] = sys.modules["google.protobuf"] = None  # no apollo extra installed
from lattune_tui.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_without_the_apollo_extra_the_other_components_work_and_apollo_says_why(
    tmp_path,
) -> None:
    """The README's install has no protobuf (Apollo's extra): --list-components and an
    Autoware --params run crashed on importing Apollo's file format, asked of every
    component; now Apollo's listing says what is missing and Autoware's run is untouched."""
    params = ROOT / "sample_logs" / "autoware" / "lateral_controller_defaults.param.yaml"

    def lattune(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-c", WITHOUT_PROTOBUF, *args], capture_output=True, text=True,
            cwd=tmp_path, timeout=300,
        )  # fmt: skip

    listed = lattune("--list-components")
    assert listed.returncode == 0 and "Traceback" not in listed.stderr, listed.stderr
    assert (
        "apollo_lqr's parameter file cannot be read here: it needs the module "
        f"google.protobuf, which is not installed: pip install -e '{ROOT}[apollo]'"
    ) in " ".join(listed.stdout.split())
    assert "parameter file: Autoware's lateral controller parameters" in listed.stdout
    scored = lattune(
        "--batch", str(ROOT / "sample_logs" / "autoware_mpc"), "--params", str(params),
        "--evaluate", str(params), "--out", str(tmp_path / "e.json"),
    )  # fmt: skip
    assert scored.returncode == 0 and "Traceback" not in scored.stderr, scored.stderr
