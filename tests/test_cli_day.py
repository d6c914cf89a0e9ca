"""What a day of headless use tripped over (issue 18), through the CLI's entry point."""

from __future__ import annotations

import socket
import subprocess
import sys

from test_cli import lattune

from conftest import SAMPLES

# An interpreter where Dask is not installed: its packages cannot be found, as without the extra.
WITHOUT_DASK = """
import importlib.abc, runpy, sys

class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in ("dask", "distributed"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, NotInstalled())
sys.argv[0] = "lattune-tui"
runpy.run_module("lattune_tui", run_name="__main__")
"""


def test_dask_without_the_extra_is_one_line_with_the_install_hint(tmp_path) -> None:
    out = tmp_path / "w.json"
    proc = subprocess.run(
        [sys.executable, "-c", WITHOUT_DASK, "--batch", str(SAMPLES / "planted.mcap"),
         "--dask", "local:2", "--out", str(out)],
        capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    (line,) = [x for x in proc.stderr.splitlines() if x.startswith("lattune-tui:")]
    assert "Dask is not installed" in line and "pip install 'lattune-core[dask]'" in line
    assert not out.exists()


def test_a_scheduler_address_where_nothing_listens_is_refused_as_such(tmp_path) -> None:
    with socket.socket() as probe:  # a port that was free a moment ago: nothing listens
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "w.json"
    proc = lattune(
        "--batch", str(SAMPLES / "planted.mcap"), "--dask", f"tcp://127.0.0.1:{port}",
        "--out", str(out),
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert f"connection refused at 127.0.0.1:{port}" in proc.stderr  # not "timed out after 30 s"
    assert not out.exists()
