"""The import's kernels are warmed before the default component's: numba compiles one
function at a time, and a bag opened while the paper planner compiled after installing
waited for all of it (57 s to its drive screen, against 6 s now)."""

from __future__ import annotations

import subprocess
import sys

import lattune_tui.app as app_module

from pilot_helpers import make_app, sync, until

# In a process of its own (the suite's others compile the import's kernels anyway): each
# numba kernel of lattune_core.io and what warm_import left it with.
COVERAGE = """
import importlib, pkgutil
import lattune_core.io as io
from numba.core.dispatcher import Dispatcher
from lattune_core.io.warmup import warm_import
found = pkgutil.walk_packages(io.__path__, "lattune_core.io.")
modules = [importlib.import_module(m.name) for m in found if ".apollo" not in m.name]
kernels = {f"{m.__name__}.{n}": k for m in modules for n, k in vars(m).items()
           if isinstance(k, Dispatcher) and k.__module__ == m.__name__}
assert kernels, "no kernels found"
cold = sorted(name for name, k in kernels.items() if k.signatures)
warm_import()
print("cold", cold)
print("missed", sorted(name for name, k in kernels.items() if not k.signatures))
print("kernels", len(kernels))
"""


def test_warm_import_compiles_every_kernel_of_the_import() -> None:
    done = subprocess.run(
        [sys.executable, "-c", COVERAGE], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    lines = dict(line.split(" ", 1) for line in done.stdout.splitlines())
    assert lines["cold"] == "[]"  # none was compiled before it
    assert lines["missed"] == "[]" and int(lines["kernels"]) >= 4


@sync
async def test_the_app_warms_the_import_before_the_planner(tmp_path, monkeypatch) -> None:
    order: list[str] = []
    monkeypatch.setattr(app_module, "warm_import", lambda: order.append("import"))
    monkeypatch.setattr(app_module, "warm_component", lambda name: order.append(name))
    app = make_app(tmp_path, None)
    async with app.run_test() as pilot:
        await until(pilot, app.planner_ready.is_set, "the warm-up")
    assert order == ["import", "paper_mpc"]
