"""What an import produces, kept to compare it bit for bit after a change to the importer.

``python scripts/import_snapshot.py dump OUT.pkl LOG [LOG …]`` imports each log
(``BAG::ROUTE.csv`` for a bag with its reference as a CSV) and pickles every
DriveLog field: arrays, references, notes, metadata. ``python
scripts/import_snapshot.py compare A.pkl B.pkl`` says which fields differ
(arrays compared with their dtype, bit for bit) and exits 1 if any do. Run the
dump with the importer before and after a change (a ``git archive`` of the old
commit on ``PYTHONPATH`` gives the old one).
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
from pathlib import Path
from typing import Any

import numpy as np

from lattune_core.io import ImportSettings, load


def snapshot(log: str) -> list[dict[str, Any]]:
    """Every field of every DriveLog that ``log`` imports to, references as dicts of arrays."""
    bag, _, route = log.partition("::")
    settings = ImportSettings(reference_csv=route, min_speed=0.1) if route else None
    rows = []
    for drive in load(bag, settings=settings) if settings else load(bag):
        row: dict[str, Any] = {}
        for field in dataclasses.fields(drive):
            value = getattr(drive, field.name)
            if field.name == "references":
                value = [dataclasses.asdict(r) for r in value]
            elif field.name == "metadata":
                value = dict(value)
            row[field.name] = value
        rows.append(row)
    return rows


def same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.asarray(a).dtype == np.asarray(b).dtype and np.array_equal(a, b)
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(map(same, a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    return a == b


def compare(a: dict[str, list[dict[str, Any]]], b: dict[str, list[dict[str, Any]]]) -> list[str]:
    """The fields that differ, as ``log #drive field``."""
    if a.keys() != b.keys():
        return [f"logs: {sorted(a)} vs {sorted(b)}"]
    out = []
    for log in a:
        if len(a[log]) != len(b[log]):
            out.append(f"{log}: {len(a[log])} drives vs {len(b[log])}")
            continue
        for i, (x, y) in enumerate(zip(a[log], b[log], strict=True)):
            out += [f"{log} #{i} {name}" for name in x if not same(x[name], y[name])]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    dump = sub.add_parser("dump", help="import logs and pickle what they import to")
    dump.add_argument("out", type=Path)
    dump.add_argument("logs", nargs="+")
    cmp = sub.add_parser("compare", help="compare two dumps bit for bit")
    cmp.add_argument("a", type=Path)
    cmp.add_argument("b", type=Path)
    args = parser.parse_args(argv)
    if args.command == "dump":
        args.out.write_bytes(pickle.dumps({log: snapshot(log) for log in args.logs}))
        return 0
    a, b = (pickle.loads(p.read_bytes()) for p in (args.a, args.b))
    differences = compare(a, b)
    for line in differences:
        print(f"differs: {line}")
    drives = sum(len(v) for v in a.values())
    print(f"{drives} drives of {len(a)} logs: " + ("bit-equal" if not differences else "DIFFERENT"))
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
