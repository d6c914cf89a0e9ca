"""``lattune-tui ARGS`` in a process of its own, as a user runs it, without the interpreter's
start-up each time.

A command's process is forked from a server (multiprocessing's forkserver, started once
per test process) that has imported the engine and the batch mode: about a second of
imports and numba's cache that each of the suite's hundred or so commands paid again.
Otherwise it is a command run from a shell: its own process, environment (the caller's
at the time of the call), working directory, no stdin, its stdout and stderr captured
at the file descriptors, its exit status the command's (``sys.exit``, ``os._exit`` and an
uncaught exception's 1 with its traceback alike), and its ``atexit`` handlers run.

What needs a fresh interpreter (what gets imported, a signal to the process group, the
installed entry point) still runs ``subprocess`` itself.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import subprocess
import sys
import tempfile
from pathlib import Path

# what every command imports: loaded once, in the server, before any fork
PRELOAD = [
    "lattune_tui.cli",
    "lattune_tui.batch",
    "lattune_core.components.paper_mpc.fast.kernels",
    "scipy.optimize",
]

_context: multiprocessing.context.ForkServerContext | None = None


def _forkserver() -> multiprocessing.context.ForkServerContext:
    global _context
    if _context is None:
        _context = multiprocessing.get_context("forkserver")
        _context.set_forkserver_preload(PRELOAD)
    return _context


def _command(args: list[str], env: dict[str, str], cwd: str, out: str, err: str) -> None:
    """The child: a shell's process for ``lattune-tui ARGS`` (runs in the fork)."""
    os.environ.clear()
    os.environ.update(env)
    os.chdir(cwd)
    for fd, path, flags in (
        (0, os.devnull, os.O_RDONLY),
        (1, out, os.O_WRONLY),
        (2, err, os.O_WRONLY),
    ):
        target = os.open(path, flags)
        os.dup2(target, fd)
        os.close(target)
    sys.stdin = open(0, closefd=False)  # noqa: SIM115 (the process's fd 0, /dev/null now)
    sys.argv = ["lattune-tui", *args]
    from lattune_tui.cli import main

    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    atexit._run_exitfuncs()  # a process ending by itself runs them; multiprocessing's does not
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def lattune(*args: str | Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run ``lattune-tui ARGS`` here and now (this process's environment and working
    directory) to its end: its exit status, stdout and stderr."""
    argv = [str(arg) for arg in args]
    with tempfile.TemporaryDirectory(prefix="lattune-cli-") as folder:
        out, err = Path(folder, "stdout"), Path(folder, "stderr")
        out.touch()
        err.touch()
        process = _forkserver().Process(
            target=_command,
            args=(argv, dict(os.environ), os.getcwd(), str(out), str(err)),
        )
        process.start()
        process.join(timeout)
        if process.is_alive():
            process.kill()
            process.join()
            raise subprocess.TimeoutExpired(["lattune-tui", *argv], timeout)
        return subprocess.CompletedProcess(
            ["lattune-tui", *argv], process.exitcode, out.read_text(), err.read_text()
        )
