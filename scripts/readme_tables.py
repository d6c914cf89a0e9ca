"""Fill the README's result tables from a benchmark JSON (python -m lattune_bench.suite --json)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from lattune_bench.suite import report_rows

ROOT = Path(__file__).resolve().parents[1]


def tuner_table(report: dict) -> str:
    lines = [
        "| tuner | log | cost initial → final | lower by | evaluations | wall |",
        "|---|---|---|---|---|---|",
    ]
    for key, log in (("tune", "test_track"), ("tune_planted", "planted")):
        for method, t in report[key].items():
            drop = 1 - t["cost_final"] / t["cost_initial"]
            lines.append(
                f"| {method} | {log} | {t['cost_initial']:.4g} → {t['cost_final']:.4g} | "
                f"{100 * drop:.0f} % | {t['evaluations']} | {t['wall_s']:.1f} s |"
            )
    return "\n".join(lines)


def minutes(seconds: float) -> str:
    whole, rest = divmod(round(seconds), 60)
    return f"{whole} min {rest} s" if rest else f"{whole} min"


def suite_row(suite: dict) -> tuple[str, str]:
    """The test suite's runs (scripts/bench_suite.py), beside the engine's figures."""
    runs = ", ".join(minutes(s) for s in suite["runs_s"])
    probes = ", ".join(f"{s:.2f} s" for s in suite["probe_s"])
    return (
        f"test suite, `{suite['command']}` ({suite['tests']}; {suite['cores']} cores, "
        f"{suite['measured']}): wall per run, their median (target); the speed probe before "
        "each run",
        f"{runs}; {minutes(suite['median_s'])} (≤ {minutes(suite['target_s'])}); {probes}",
    )


def bench_table(report: dict) -> str:
    rows = ["| measure | value |", "|---|---|"]
    measures = report_rows(report) + ([suite_row(report["suite"])] if "suite" in report else [])
    rows += [f"| {a} | {b} |".replace("|Δd|", "\\|Δd\\|") for a, b in measures]
    return "\n".join(rows)


def filled(text: str, report: dict) -> str:
    """The README's text with its tables made from ``report``."""
    tables = {"TUNER_TABLE": tuner_table(report), "BENCH_TABLE": bench_table(report)}
    for marker, table in tables.items():
        start, end = f"<!-- {marker} -->", f"<!-- /{marker} -->"
        head, rest = text.split(start)
        _, tail = rest.split(end)
        text = f"{head}{start}\n{table}\n{end}{tail}"
    return text


def main() -> None:
    report = json.loads(Path(sys.argv[1]).read_text())
    readme = ROOT / "README.md"
    readme.write_text(filled(readme.read_text(), report))


if __name__ == "__main__":
    main()
