"""Time Apollo's LQR in closed loop: µs per 100 Hz control step, and its sensitivities' cost.

The drives are :func:`lattune_bench.apollo.sweep_drive`'s: a winding road while the speed
sweeps 2 → 22 m/s and back every two minutes, across every knot of the shipped conf's gain
schedulers (4 … 25 m/s) and below the 3 m/s switch speed (the lead-lag). The recorded
speed is sampled at 10 Hz (a ROS-style drive) or 100 Hz (an Apollo record imported at
the controller's rate): the gains are solved once per distinct speed sample, so the
100 Hz drive solves ``SolveLQRProblem`` (150 iterations) at nearly every step.

Figures (CPU seconds of this process, medians of ``--repeats`` with their spread; the
machine is shared, and wall times there count the other jobs' turns):
the compiled kernel's µs per step (run, and run with the sensitivities of the default
free parameters and of all 16), the NumPy reference's µs per step (on 2 s of drive), and
an hour's drive at 100 Hz: preparation, run and sensitivities in seconds.

    python scripts/bench_apollo_lqr.py                # the hour included
    python scripts/bench_apollo_lqr.py --minutes 5 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

from lattune_bench.apollo import sweep_drive
from lattune_core.components.apollo_lqr import fast, tuned
from lattune_core.components.apollo_lqr.backend import warmup
from lattune_core.components.apollo_lqr.loop import reference_loop, steering_plant
from lattune_core.components.apollo_lqr.settings import LqrSettings

SETTINGS = LqrSettings()
PLANT = steering_plant(SETTINGS)
FREE = tuple(n for n in tuned.NAMES if n not in tuned.HELD_DEFAULT)


def timed(work: Callable[[], object], repeats: int) -> list[float]:
    """The process's CPU seconds of each repeat: the kernels run on one thread, and on a
    machine shared with other jobs its wall time counts their turns too."""
    out = []
    for _ in range(repeats):
        start = time.process_time()
        work()
        out.append(time.process_time() - start)
    return out


def summary(seconds: list[float], per: float = 1.0, unit: float = 1.0) -> dict[str, float]:
    values = [s / per * unit for s in seconds]
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def kernel_figures(minutes: float, rate_hz: float, repeats: int) -> dict[str, object]:
    drive = sweep_drive(minutes, rate_hz)
    inputs = fast.prepare(drive, SETTINGS)
    steps = len(inputs.loop.ticks) - 1

    def plain() -> None:
        fast.at_samples(drive, inputs, fast.run(drive, inputs, SETTINGS, PLANT))

    def with_sensitivities(names: tuple[str, ...]) -> Callable[[], None]:
        def work() -> None:
            ran = fast.run(drive, inputs, SETTINGS, PLANT, names)
            fast.sensitivities_at_samples(drive, inputs, ran)

        return work

    run = summary(timed(plain, repeats), steps, 1e6)
    free = summary(timed(with_sensitivities(FREE), repeats), steps, 1e6)
    every = summary(timed(with_sensitivities(tuned.NAMES), repeats), steps, 1e6)
    return {
        "recorded_rate_hz": rate_hz,
        "steps": steps,
        "distinct_speeds": len(inputs.speeds),
        "run_us_per_step": run,
        "sensitivities_free_us_per_step": free,
        "sensitivities_all_us_per_step": every,
        "sensitivities_free_over_run": free["median"] / run["median"],
        "sensitivities_all_over_run": every["median"] / run["median"],
    }


def reference_figures(repeats: int) -> dict[str, object]:
    drive = sweep_drive(2.0 / 60.0, 100.0)
    inputs = fast.prepare(drive, SETTINGS)
    steps = len(inputs.loop.ticks) - 1
    seconds = timed(lambda: reference_loop(drive, SETTINGS, PLANT, inputs.loop), repeats)
    return {"steps": steps, "us_per_step": summary(seconds, steps, 1e6)}


def hour_figures(minutes: float, repeats: int) -> dict[str, object]:
    drive = sweep_drive(minutes, 100.0)
    prepared = timed(lambda: fast.prepare(drive, SETTINGS), 1)
    inputs = fast.prepare(drive, SETTINGS)

    def plain() -> None:
        fast.at_samples(drive, inputs, fast.run(drive, inputs, SETTINGS, PLANT))

    def sensitivities() -> None:
        ran = fast.run(drive, inputs, SETTINGS, PLANT, FREE)
        fast.sensitivities_at_samples(drive, inputs, ran)

    return {
        "minutes": minutes,
        "steps": len(inputs.loop.ticks) - 1,
        "prepare_s": prepared[0],
        "run_s": summary(timed(plain, repeats)),
        "sensitivities_free_s": summary(timed(sensitivities, repeats)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="the long drive's length")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    started = time.process_time()
    warmup()
    compile_s = time.process_time() - started
    figures = {
        "compile_or_cache_load_s": compile_s,
        "kernel_10hz": kernel_figures(10.0, 10.0, args.repeats),
        "kernel_100hz": kernel_figures(10.0, 100.0, args.repeats),
        "reference": reference_figures(max(1, args.repeats // 2)),
        "long_drive": hour_figures(args.minutes, max(1, args.repeats // 2)),
    }
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
