"""The README's result tables are docs/bench.json, as scripts/readme_tables.py writes them:
a figure typed into the README by hand, or a bench file not carried into it, fails."""

import importlib.util
import json

from conftest import ROOT


def test_the_readmes_tables_are_the_benchmark_files() -> None:
    spec = importlib.util.spec_from_file_location(
        "readme_tables", ROOT / "scripts" / "readme_tables.py"
    )
    tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables)
    report = json.loads((ROOT / "docs" / "bench.json").read_text())
    text = (ROOT / "README.md").read_text()
    assert tables.filled(text, report) == text
