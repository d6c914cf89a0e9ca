"""The engine never imports a UI package, and batch mode never imports Textual."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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
