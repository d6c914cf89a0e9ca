"""Benchmark: ``python -m lattune_bench.suite [--quick] [--json FILE]``.

Measures, on the sample logs and on this machine, what the engine's speed
targets are about: per-step and per-run time of both planner backends, exact
vs central-difference gradients, a population of weight sets in one pass against
lone runs (``--only batched``), one UKF pass, every tuner from p₀ to its own stop,
and how a closed-loop run scales with drive length (time and peak memory, each
length in a fresh process so the peaks do not mix), the import of a ROS 2 bag per
recorded hour (``--only import`` runs that section alone), and one evaluation of a
fleet of 200 drives serial, threaded and on Dask (:mod:`.fleet`, ``--only
fleet``), and the Autoware MPC component's kernel, reference and 1 h tune
(:mod:`.autoware`, ``--only autoware``), Apollo's LQR through the evaluator with
the free columns' sensitivities (:mod:`.apollo`, ``--only apollo``), lm's bytes per
Jacobian, lm on Dask and a one-hour drive's peak memory (:mod:`.lm`, ``--only
lm``), how fast the command and the app start (:mod:`.startup`, ``--only
startup``), and what the KPIs add to a run and a limit to a tuning (:mod:`.kpis`,
``--only kpis``). Timings are medians of repeated runs; numba's compilation is done
before any timing.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lattune_bench.fleet import bench_fleet
from lattune_bench.fleet import report_rows as fleet_rows
from lattune_bench.lm import bench_lm
from lattune_bench.lm import report_rows as lm_rows
from lattune_bench.samples import build_planted_campaign
from lattune_bench.startup import bench_startup
from lattune_bench.startup import report_rows as startup_rows
from lattune_core import __version__
from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc import Q_J
from lattune_core.components.paper_mpc.settings import (
    P0,
    WEIGHT_NAMES,
    PlannerSettings,
    weight_bounds,
)
from lattune_core.drive import DriveLog
from lattune_core.evaluate.evaluator import SerialEvaluator, ThreadedEvaluator
from lattune_core.io import drive_from_arrays, load_drive_log
from lattune_core.parameters import Schedule
from lattune_core.plants import Plant
from lattune_core.problem import TuningProblem
from lattune_core.reference import ReferencePath
from lattune_core.sim import Simulation
from lattune_core.tuners import GLOBAL_DEFAULT
from lattune_core.tuning import available_tuners, tune

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"  # lattune_bench/ beside it
SETTINGS = PlannerSettings()


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def exact_gradient(drive: DriveLog, weights: np.ndarray) -> np.ndarray:
    """dJ/dp from one run with forward sensitivities: 2 Σₜ (xₜ − C y)ᵀ Q_J Sₜ."""
    from lattune_core.components.paper_mpc import fast

    trace, sens = fast.run_with_sensitivities(drive, SETTINGS, weights)
    err = (trace.states - drive.measured_states()) * Q_J
    return 2.0 * np.einsum("tc,tcp->p", err, sens)


def central_gradient(drive: DriveLog, weights: np.ndarray, log_step: float) -> np.ndarray:
    """dJ/dp by central differences in log p (10 runs): pᵢ·e^{±h}, divided out to dJ/dpᵢ."""
    grad = np.empty(5)
    for i in range(5):
        up, down = weights.copy(), weights.copy()
        up[i] *= np.exp(log_step)
        down[i] *= np.exp(-log_step)
        h = (up[i] - down[i]) / 2
        cost_up = closed_loop(drive, SETTINGS, up, backend="fast").cost
        cost_down = closed_loop(drive, SETTINGS, down, backend="fast").cost
        grad[i] = (cost_up - cost_down) / (2 * h)
    return grad


def bench_backends(drive: DriveLog, quick: bool) -> dict[str, Any]:
    n_steps = drive.n_samples - 1
    ref_run = median_time(
        lambda: closed_loop(drive, SETTINGS, P0, backend="casadi"), 1 if quick else 3
    )
    fast_run = median_time(
        lambda: closed_loop(drive, SETTINGS, P0, backend="fast"), 5 if quick else 20
    )
    a = closed_loop(drive, SETTINGS, P0, backend="casadi")
    b = closed_loop(drive, SETTINGS, P0, backend="fast")
    return {
        "samples": drive.n_samples,
        "reference_run_s": ref_run,
        "fast_run_s": fast_run,
        "reference_us_per_step": 1e6 * ref_run / n_steps,
        "fast_us_per_step": 1e6 * fast_run / n_steps,
        "speedup": ref_run / fast_run,
        "max_abs_d_difference_m": float(np.max(np.abs(a.states[:, 0] - b.states[:, 0]))),
        "cost_rel_difference": abs(a.cost - b.cost) / a.cost,
    }


def bench_gradient(drive: DriveLog, quick: bool) -> dict[str, Any]:
    repeats = 3 if quick else 10
    run_s = median_time(lambda: closed_loop(drive, SETTINGS, P0, backend="fast"), repeats)
    exact_s = median_time(lambda: exact_gradient(drive, P0), repeats)
    fd_s = median_time(lambda: central_gradient(drive, P0, 1e-3), max(1, repeats // 3))
    exact = exact_gradient(drive, P0)
    fd = central_gradient(drive, P0, 1e-3)
    # compare in log-weight coordinates, p·dJ/dp, where all five components are commensurate
    exact_log, fd_log = exact * P0, fd * P0
    return {
        "exact_s": exact_s,
        "central_difference_s": fd_s,
        "exact_over_run": exact_s / run_s,
        "central_over_run": fd_s / run_s,
        "exact": exact.tolist(),
        "central": fd.tolist(),
        "max_rel_error": float(np.max(np.abs(exact_log - fd_log)) / np.max(np.abs(fd_log))),
        "component_rel_error": (np.abs(exact - fd) / np.maximum(np.abs(fd), 1e-300)).tolist(),
    }


# the plant and schedule timed against the ideal plant with constant weights (issue goals:
# delay_lag ≤ 1.3×, a 3-knot schedule ≤ 1.1×, a gradient ≤ 1.3× a run of the same model)
BENCH_PLANT = Plant("delay_lag", delay_s=0.03, tau_s=0.02)
BENCH_SCHEDULE = Schedule((18.0, 21.0, 24.0))


def interleaved_medians(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """The median time of each function, timed in turn within every repeat: ratios between
    them then see the same machine load (one after another, a drift in load or clock
    showed up as a 1.3× difference between two identical runs)."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def bench_models(drive: DriveLog, quick: bool) -> dict[str, Any]:
    """µs per closed-loop step and gradient/run ratios of each plant and parameterisation."""
    from lattune_core.components.paper_mpc import fast

    repeats = 5 if quick else 20
    n_steps = drive.n_samples - 1
    models = {
        "ideal": Simulation(SETTINGS),
        "delay_lag": Simulation(SETTINGS, BENCH_PLANT),
        # the same closed loop as the ideal one (to 1e-14): the plant's own cost alone
        "delay_lag_zero": Simulation(SETTINGS, Plant("delay_lag", 0.0, 0.0)),
        "schedule_3_knots": Simulation(SETTINGS, schedule=BENCH_SCHEDULE),
    }
    out: dict[str, Any] = {"plant": BENCH_PLANT.describe(), "speeds": list(BENCH_SCHEDULE.speeds)}
    fns: dict[str, Callable[[], object]] = {}
    for name, sim in models.items():
        theta = sim.schedule.expand(P0, len(P0))
        fast.run(drive, sim, theta)  # compile and cache the per-drive data first
        fast.run_with_sensitivities(drive, sim, theta)
        fns[name] = lambda sim=sim, theta=theta: fast.run(drive, sim, theta)
        fns[f"{name} gradient"] = lambda sim=sim, theta=theta: fast.run_with_sensitivities(
            drive, sim, theta
        )
    medians = interleaved_medians(fns, repeats)
    for name in models:
        run_s, grad_s = medians[name], medians[f"{name} gradient"]
        out[name] = {
            "us_per_step": 1e6 * run_s / n_steps,
            "gradient_us_per_step": 1e6 * grad_s / n_steps,
            "gradient_over_run": grad_s / run_s,
        }
    ideal = out["ideal"]["us_per_step"]
    out["delay_lag_over_ideal"] = out["delay_lag"]["us_per_step"] / ideal
    # behind a real delay the paper's weights hit the input bounds more often (more
    # active-set passes a step): the rest of delay_lag_over_ideal is that loop, not the plant
    out["plant_step_over_ideal"] = out["delay_lag_zero"]["us_per_step"] / ideal
    out["schedule_over_constant"] = out["schedule_3_knots"]["us_per_step"] / ideal
    return out


# weights held in a paper tuning: the default (w_u), then three of the five
HELD_SETS = (("w_u",), ("w_theta", "w_kappa_dot", "w_u"))


def bench_held(drive: DriveLog, quick: bool) -> dict[str, Any]:
    """A paper run with sensitivities when weights are held: all tangents carried (as every
    such run did before ``Want.columns`` reached the paper planner) against the free ones
    only, timed in turn with a plain run; with constant weights and the 3-knot schedule."""
    from lattune_core.components.paper_mpc import fast

    repeats = 5 if quick else 20
    n_steps = drive.n_samples - 1
    out: dict[str, Any] = {"held_sets": [list(h) for h in HELD_SETS]}
    models = {
        "constant": Simulation(SETTINGS),
        "schedule_3_knots": Simulation(SETTINGS, schedule=BENCH_SCHEDULE),
    }
    for label, sim in models.items():
        theta = sim.schedule.expand(P0, len(P0))[None, :]
        names = sim.parameter_names

        def sensitivities(columns: list[int] | None, sim=sim, theta=theta) -> object:
            return fast.run_many_with_sensitivities(drive, sim, theta, columns=columns)

        fns: dict[str, Callable[[], object]] = {
            "run": lambda sim=sim, theta=theta: fast.run(drive, sim, theta[0]),
            "all": lambda f=sensitivities: f(None),
        }
        for held in HELD_SETS:
            free = [i for i, n in enumerate(names) if n.split("@")[0] not in held]
            fns[f"{len(held)} held"] = lambda f=sensitivities, free=free: f(free)
        for fn in fns.values():
            fn()  # compiled, per-drive data cached
        medians = interleaved_medians(fns, repeats)
        row: dict[str, Any] = {"columns": len(names)}
        for name, t in medians.items():
            row[name] = {"us_per_step": 1e6 * t / n_steps, "over_run": t / medians["run"]}
        out[label] = row
    return out


# A planner free to turn as tight as a car can, and the paper's bounds (κ ≤ 0.04 1/m)
CITY_PLANNER = PlannerSettings(
    x_min=(-2.0, -1000.0, -0.5, -2.0), x_max=(2.0, 1000.0, 0.5, 2.0), u_min=-5.0, u_max=5.0
)


def city_drive() -> DriveLog:
    """90° corners of 7 m radius at 8 m/s (κ = 0.14 1/m, as KITTI 00's corners), recorded
    from CITY_PLANNER: beyond the paper planner's envelope (tests/test_envelope.py's drive too)."""
    from lattune_bench.samples import clothoid_road

    pieces = [(60.0, 0.0)]
    for turn in (1, -1, 1, 1, -1):
        pieces += [(4.0, turn / 7.0), (7.0, turn / 7.0), (4.0, 0.0), (40.0, 0.0)]
    road = clothoid_road(pieces)
    t = np.arange(0.0, 40.0, 0.1)
    v = np.full_like(t, 8.0)
    s = 2.0 + 8.0 * t
    theta_r, kappa_r, _ = road.sample(s)
    seed = drive_from_arrays(t, s, v, np.zeros_like(t), theta_r, kappa_r, road)
    recorded = closed_loop(seed, CITY_PLANNER, P0, backend="fast")
    if recorded.failure is not None:
        raise RuntimeError(f"the city drive: {recorded.failure}")
    return drive_from_arrays(t, s, v, *recorded.states[:, :3].T, road)


def bench_beyond(quick: bool) -> dict[str, Any]:
    """The paper planner's steps beyond its envelope: on the city drive at the paper's bounds
    most QPs are infeasible, and each such step is the compiled solver's proof and then
    its softened QP; against the same drive within CITY_PLANNER's bounds, where no QP is
    softened. Timed in turn."""
    from lattune_core.components.paper_mpc import fast

    drive = city_drive()
    n_steps = drive.n_samples - 1
    paper = PlannerSettings()
    fns: dict[str, Callable[[], object]] = {
        "inside": lambda: fast.run(drive, CITY_PLANNER, P0),
        "beyond": lambda: fast.run(drive, paper, P0),
        "beyond_sensitivities": lambda: fast.run_with_sensitivities(drive, paper, P0),
    }
    for fn in fns.values():  # compiled and drive data made, untimed: the inside run's first
        fn()  # call made its drive data, and its figure 34 µs per step for 3
    softened = fast.run(drive, paper, P0).softened.size
    medians = interleaved_medians(fns, 2 if quick else 5)
    inside, beyond = medians["inside"], medians["beyond"]
    return {
        "steps": n_steps,
        "softened_steps": softened,
        "inside_us_per_step": 1e6 * inside / n_steps,
        "beyond_us_per_step": 1e6 * beyond / n_steps,
        "beyond_sensitivities_us_per_step": 1e6 * medians["beyond_sensitivities"] / n_steps,
        "us_per_softened_step": 1e6 * (beyond - inside) / max(softened, 1),
        "target_us_per_step": 20.0,
    }


def beyond_rows(b: dict[str, Any]) -> list[tuple[str, str]]:
    return [
        (f"paper planner beyond its envelope ({b['softened_steps']} of {b['steps']} steps "
         "softened): µs per step inside, beyond (with sensitivities), per softened step "
         "(target ≤ 20)",
         f"{b['inside_us_per_step']:.1f}, {b['beyond_us_per_step']:.0f} "
         f"({b['beyond_sensitivities_us_per_step']:.0f}), {b['us_per_softened_step']:.0f}")
    ]  # fmt: skip


POPULATION = 16  # issue 19's population size: per candidate-step against a lone run's step


def bench_batched(drive: DriveLog, quick: bool) -> dict[str, Any]:
    """19 weight sets run separately, in one pass on one thread and on all threads; and
    the population goal: POPULATION sets in lockstep on one thread against the same sets
    run one after another, timed in turn."""
    from lattune_core.components.paper_mpc import fast

    rng = np.random.default_rng(0)
    weights = P0 * np.exp(rng.normal(0.0, 0.5, size=(19, 5)))
    repeats = 1 if quick else 3
    separate = median_time(lambda: [fast.run(drive, SETTINGS, w) for w in weights], repeats)
    one_thread = median_time(lambda: fast.run_many(drive, SETTINGS, weights, threads=1), repeats)
    batched = median_time(lambda: fast.run_many(drive, SETTINGS, weights), repeats)
    population = weights[:POPULATION]
    medians = interleaved_medians(
        {
            "lone": lambda: [fast.run(drive, SETTINGS, w) for w in population],
            "population": lambda: fast.run_many(drive, SETTINGS, population, threads=1),
        },
        3 if quick else 10,
    )
    candidate_steps = POPULATION * (drive.n_samples - 1)
    return {
        "weight_sets": len(weights),
        "separate_s": separate,
        "batched_one_thread_s": one_thread,
        "batched_s": batched,
        "speedup": separate / batched,
        "population": {
            "weight_sets": POPULATION,
            "lone_us_per_step": 1e6 * medians["lone"] / candidate_steps,
            "us_per_candidate_step": 1e6 * medians["population"] / candidate_steps,
            "per_candidate_over_lone": medians["population"] / medians["lone"],
            "target": 0.6,
        },
    }


# The paper's way: CasADi planner, numerical gradients, fixed gd step, all five weights free.
PAPER_STYLE: dict[str, dict[str, Any]] = {
    "gd": {"gradient": "central", "step_rule": "fixed"},
    "ml": {"gradient": "central"},
    "ukf": {},
}


# gd past the saddle plateau where its line search stops (docs/method.md)
GD_VARIANTS: dict[str, dict[str, Any]] = {
    "gd (bb, ε = 0, K = 200)": {"step_rule": "bb", "tolerance": 0.0, "max_iter": 200},
}


def bench_tuners(
    drive: DriveLog,
    backend: str,
    methods: list[str],
    options: dict[str, dict[str, Any]] | None = None,
    held: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    out = {}
    for method in methods:
        problem = (
            TuningProblem(drive, backend=backend)
            if held is None
            else TuningProblem(drive, backend=backend, held=held)
        )
        result = tune(problem, method, (options or {}).get(method))
        out[method] = {
            "wall_s": result.wall_s,
            "evaluations": result.evaluations,
            "iterations": result.iterations,
            "cost_initial": result.cost_initial,
            "cost_final": result.cost_final,
            "message": result.message,
        }
    return out


GLOBAL_TUNERS = ("cmaes", "de")  # measured in their own section, from a far start
FAR_START = np.array([1e4, 1e-5, 1e-5, 1e-5, 2e-6])


def bench_campaign(quick: bool) -> dict[str, Any]:
    """One evaluation of a generated campaign (20 drives of 60 s), serial and threaded."""
    drives = build_planted_campaign(20, 60.0, seed=20261215)
    repeats = 1 if quick else 3
    with SerialEvaluator() as serial, ThreadedEvaluator() as threaded:
        for evaluator in (serial, threaded):
            evaluator.prepare(drives, SETTINGS, "fast")
            evaluator.evaluate(P0)  # per-drive data and compilation before timing
        serial_s = median_time(lambda: serial.evaluate(P0), repeats)
        threaded_s = median_time(lambda: threaded.evaluate(P0), repeats)
        threads = threaded.threads
        same = serial.evaluate(P0)[0].cost == threaded.evaluate(P0)[0].cost
    return {
        "drives": len(drives),
        "samples": sum(d.n_samples for d in drives),
        "threads": threads,
        "serial_s": serial_s,
        "threaded_s": threaded_s,
        "parallel_efficiency": serial_s / (threaded_s * threads),
        "costs_identical": same,
    }


def _global_run(problem: TuningProblem, method: str, options: dict, starts: int = 0) -> dict:
    with ThreadedEvaluator() as evaluator:
        result = tune(problem, method, options, evaluator=evaluator, starts=starts)
    return {
        "method": method,
        "evaluations": result.nfev,
        "wall_s": result.wall_s,
        "cost_initial": result.cost_initial,
        "cost_final": result.cost_final,
        "message": result.message,
    }


def bench_global(planted: DriveLog, test_track: DriveLog) -> dict[str, Any]:
    """From the far start on the planted drive: cmaes, de, lm from 8 starts; and the default
    global method from p₀ on the test track."""
    planted_weights = np.array([float(planted.metadata[f"planted_{n}"]) for n in WEIGHT_NAMES])
    floor = closed_loop(planted, SETTINGS, planted_weights).cost
    far = TuningProblem(planted, bounds=weight_bounds(p0=FAR_START))
    out: dict[str, Any] = {"planted_cost": floor}
    for name, method, options, starts in (
        ("cmaes", "cmaes", {"max_evaluations": 1500}, 0),
        ("de", "de", {"max_evaluations": 1500}, 0),
        ("starts", "lm", {}, 8),
    ):
        out[name] = _global_run(far, method, options, starts)
        out[name]["over_planted"] = out[name]["cost_final"] / floor
    out["test_track"] = _global_run(TuningProblem(test_track), GLOBAL_DEFAULT, {})
    return out


def repeat_drive(drive: DriveLog, times: int) -> DriveLog:
    """The drive driven ``times`` times around a road made of its reference laid end to end."""
    ref = drive.references[0]
    length, turn = ref.s[-1] - ref.s[0], ref.theta[-1] - ref.theta[0]
    span = drive.t[-1] + float(np.median(drive.dt))
    laps = range(times)
    s_ref = np.concatenate(
        [ref.s[:-1] + j * length for j in laps] + [ref.s[-1:] + (times - 1) * length]
    )
    th_ref = np.concatenate(
        [ref.theta[:-1] + j * turn for j in laps] + [ref.theta[-1:] + (times - 1) * turn]
    )
    k_ref = np.concatenate([ref.kappa[:-1] for _ in laps] + [ref.kappa[-1:]])
    lap = lambda a, off: np.concatenate([a + j * off for j in laps])  # noqa: E731
    return dataclasses.replace(
        drive,
        t=lap(drive.t, span),
        s=lap(drive.s, length),
        v=np.tile(drive.v, times),
        d=np.tile(drive.d, times),
        theta=lap(drive.theta, turn),
        kappa=np.tile(drive.kappa, times),
        references=(ReferencePath(s_ref, th_ref, k_ref),),
        reference_index=np.zeros(drive.n_samples * times, dtype=int),
    )


_SCALING_CHILD = """
import json, resource, sys, time
from lattune_bench.suite import SETTINGS, repeat_drive, SAMPLES
from lattune_core.closed_loop import closed_loop
from lattune_core.io import drive_from_arrays, load_drive_log
from lattune_core.components.paper_mpc.settings import P0
drive = repeat_drive(load_drive_log(SAMPLES / "test_track.mcap"), int(sys.argv[1]))
closed_loop(drive, SETTINGS, P0, backend="fast")
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
start = time.perf_counter()
run = closed_loop(drive, SETTINGS, P0, backend="fast")
elapsed = time.perf_counter() - start
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"samples": drive.n_samples, "run_s": elapsed, "peak_mb": peak / 1024,
                  "baseline_mb": before / 1024, "cost": run.cost}))
"""


def bench_scaling(factors: list[int]) -> dict[str, Any]:
    out = {}
    for factor in factors:
        proc = subprocess.run(
            [sys.executable, "-c", _SCALING_CHILD, str(factor)],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        out[str(factor)] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


_IMPORT_CHILD = """
import json, sys, time, tracemalloc
from lattune_core.io import load
times, cpu = [], []
for _ in range(int(sys.argv[2])):
    start, start_cpu = time.perf_counter(), time.process_time()
    drives = load(sys.argv[1])
    times.append(time.perf_counter() - start)
    cpu.append(time.process_time() - start_cpu)
    del drives
tracemalloc.start()
drives = load(sys.argv[1])
_, peak = tracemalloc.get_traced_memory()
print(json.dumps({"import_runs_s": times, "import_cpu_s": cpu, "peak_mb": peak / 2**20,
                  "samples": sum(d.n_samples for d in drives)}))
"""


def bench_road(length_m: float) -> np.ndarray:
    """Map points every metre of a winding road: κ(s) = 0.008 sin(2π s / 600 m)."""
    s = np.arange(0.0, length_m, 1.0)
    heading = np.cumsum(0.008 * np.sin(2 * np.pi * s / 600.0))
    return np.column_stack([np.cumsum(np.cos(heading)), np.cumsum(np.sin(heading))])


def bench_import(minutes: float, repeats: int = 3) -> dict[str, Any]:
    """Import of an Autoware-style bag: odometry at 50 Hz, 200-point snapshots at 10 Hz.

    The bag is written first (not timed); the import runs ``repeats`` times in a
    fresh process, then once under tracemalloc for its peak allocation (numpy's
    included). ``s_per_hour`` is the median run scaled to one recorded hour
    (``cpu_s_per_hour`` its CPU time, which a loaded machine does not stretch); the
    recording is minutes long, so that the ~30 ms an import costs whatever its
    length (schemas parsed, decoders generated) is not scaled up with it.
    """
    from lattune_bench.samples_ros2 import UTM_ORIGIN, simulate, write_autoware_bag

    duration = 60.0 * minutes
    drive = simulate(
        bench_road(25.0 * duration + 500.0), rate_hz=10, duration_s=duration, origin=UTM_ORIGIN
    )
    with tempfile.TemporaryDirectory() as tmp:
        bag = write_autoware_bag(Path(tmp) / "bench", drive, odometry_hz=50.0)
        proc = subprocess.run(
            [sys.executable, "-c", _IMPORT_CHILD, str(bag), str(repeats)],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        out = json.loads(proc.stdout.strip().splitlines()[-1])
        out["bag_mb"] = bag.stat().st_size / 2**20
    runs = out["import_runs_s"]
    out["import_s"] = float(np.median(runs))
    out["recorded_s"] = duration
    out["s_per_hour"] = out["import_s"] * 3600.0 / duration
    out["s_per_hour_best"] = min(runs) * 3600.0 / duration
    # the process's CPU time: what the import costs whatever else the machine runs
    out["cpu_s_per_hour"] = float(np.median(out["import_cpu_s"])) * 3600.0 / duration
    return out


def import_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    i = r["import"]
    runs = f"per recorded hour (median of {len(i['import_runs_s'])})"
    if "cpu_s_per_hour" not in i:  # a report from before the CPU time was measured
        return [
            (f"ROS 2 bag import ({i['recorded_s']:.0f} s recorded, {i['bag_mb']:.1f} MB): "
             f"{runs}, peak memory", f"{i['s_per_hour']:.1f} s, {i['peak_mb']:.0f} MB")
        ]  # fmt: skip
    return [
        (f"ROS 2 bag import ({i['recorded_s']:.0f} s recorded, {i['bag_mb']:.1f} MB): "
         f"{runs}, its CPU time, peak memory",
         f"{i['s_per_hour']:.1f} s, {i['cpu_s_per_hour']:.1f} s, {i['peak_mb']:.0f} MB")
    ]  # fmt: skip


# the sections that need neither the sample logs nor the paper planner compiled: each is the
# module lattune_bench.NAME with its bench_NAME(quick) and report_rows(section)
ON_THEIR_OWN = ("startup", "autoware", "apollo", "kpis")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lattune_bench.suite", description=__doc__)
    parser.add_argument(
        "--quick", action="store_true", help="fewer repeats, no reference tuners, no global search"
    )
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    parser.add_argument(
        "--only",
        choices=[
            "campaign",
            "global",
            "import",
            "fleet",
            "models",
            "held",
            "beyond",
            "batched",
            "autoware",
            "apollo",
            "startup",
            "lm",
            "kpis",
        ],
        help="run only this section (and print JSON)",
    )
    args = parser.parse_args(argv)
    import_minutes = 5.0 if args.quick else 20.0
    if args.only == "import":  # needs neither the sample logs nor a compiled planner
        print(json.dumps({"import": bench_import(import_minutes)}, indent=2))
        return 0
    if args.only in ON_THEIR_OWN:  # fresh processes, or drives and kernels of their own
        module = importlib.import_module(f"lattune_bench.{args.only}")
        section = {args.only: getattr(module, f"bench_{args.only}")(args.quick)}
        for measure, value in module.report_rows(section):
            print(f"{measure}: {value}", file=sys.stderr)
        print(json.dumps(section, indent=2))
        return 0
    test_track = load_drive_log(SAMPLES / "test_track.mcap")
    planted = load_drive_log(SAMPLES / "planted.mcap")
    closed_loop(test_track, SETTINGS, P0, backend="fast")  # compile before timing
    report: dict[str, Any] = {"version": __version__, "quick": args.quick}
    if args.only is not None:
        sections = {
            "campaign": lambda: bench_campaign(args.quick),
            "global": lambda: bench_global(planted, test_track),
            "fleet": lambda: bench_fleet(args.quick, log=lambda s: print(s, file=sys.stderr)),
            "models": lambda: bench_models(test_track, args.quick),
            "held": lambda: bench_held(test_track, args.quick),
            "beyond": lambda: bench_beyond(args.quick),
            "batched": lambda: bench_batched(test_track, args.quick),
            "lm": lambda: bench_lm(test_track, args.quick),
        }
        section = sections[args.only]()
        if args.only == "lm":
            for measure, value in lm_rows({"lm": section}):
                print(f"{measure}: {value}", file=sys.stderr)
        print(json.dumps({args.only: section}, indent=2))
        return 0
    print("backends …", file=sys.stderr)
    report["backends"] = {
        "test_track": bench_backends(test_track, args.quick),
        "planted": bench_backends(planted, args.quick),
    }
    tt = report["backends"]["test_track"]
    report["backend_speedup"] = tt["speedup"]
    report["fast_us_per_step"] = tt["fast_us_per_step"]
    print("gradients …", file=sys.stderr)
    report["gradient"] = bench_gradient(test_track, args.quick)
    report["gradient_over_run"] = report["gradient"]["exact_over_run"]
    report["gradient_fd_rel_error"] = report["gradient"]["max_rel_error"]
    print("plants and schedules …", file=sys.stderr)
    report["models"] = bench_models(test_track, args.quick)
    print("sensitivities with weights held …", file=sys.stderr)
    report["held"] = bench_held(test_track, args.quick)
    print("beyond the paper planner's envelope …", file=sys.stderr)
    report["beyond"] = bench_beyond(args.quick)
    print("batched evaluation …", file=sys.stderr)
    report["batched"] = bench_batched(test_track, args.quick)
    print("UKF pass …", file=sys.stderr)
    ukf = tune(TuningProblem(test_track, backend="fast"), "ukf", {"passes": 1, "checkpoints": 1})
    report["ukf_pass_s"] = ukf.wall_s
    print("tuners …", file=sys.stderr)
    methods = sorted(set(available_tuners()) - set(GLOBAL_TUNERS))
    report["tune"] = bench_tuners(test_track, "fast", methods)
    report["tune"].update(
        {
            name: bench_tuners(test_track, "fast", ["gd"], {"gd": opts})["gd"]
            for name, opts in GD_VARIANTS.items()
        }
    )
    report["tune_planted"] = bench_tuners(planted, "fast", methods)
    if not args.quick:
        print("paper-style tuners on the CasADi reference (minutes) …", file=sys.stderr)
        report["tune_reference_paper_style"] = bench_tuners(
            test_track, "casadi", sorted(PAPER_STYLE), PAPER_STYLE, held=()
        )
        best = min(t["cost_final"] for t in report["tune_reference_paper_style"].values())
        report["best_reference_paper_style_cost"] = best
    print("campaign …", file=sys.stderr)
    report["campaign"] = bench_campaign(args.quick)
    if not args.quick:
        print("global search (minutes) …", file=sys.stderr)
        report["global"] = bench_global(planted, test_track)
    print("scaling …", file=sys.stderr)
    report["scaling"] = bench_scaling([1, 4, 16] if args.quick else [1, 4, 16, 48])
    print("ROS 2 bag import …", file=sys.stderr)
    report["import"] = bench_import(import_minutes)
    report["import.s_per_hour"] = report["import"]["s_per_hour"]
    report["import.peak_mb"] = report["import"]["peak_mb"]
    print("fleet (serial, threaded, Dask local:2) …", file=sys.stderr)
    report["fleet"] = bench_fleet(args.quick, log=lambda line: print(line, file=sys.stderr))
    print("lm: bytes per Jacobian, on Dask, a one-hour drive's memory …", file=sys.stderr)
    report["lm"] = bench_lm(test_track, args.quick)
    print("start-up (fresh processes) …", file=sys.stderr)
    report["startup"] = bench_startup(args.quick)
    print("KPIs and limits (minutes: the Autoware example within a limit) …", file=sys.stderr)
    from lattune_bench.kpis import bench_kpis  # it reads this module's samples and helpers

    report["kpis"] = bench_kpis(args.quick)
    print_report(report)
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


def held_rows(h: dict[str, Any]) -> list[tuple[str, str]]:
    """A run with sensitivities over a plain run: all tangents, then only the free ones."""
    rows = []
    for label in ("constant", "schedule_3_knots"):
        c = h[label]
        held = [f"{len(s)} held" for s in h["held_sets"]]
        rows.append(
            (f"paper run with sensitivities ({label.replace('_', ' ')}, {c['columns']} "
             f"columns) over a plain run: all carried; free only with {', '.join(held)}",
             f"{c['all']['over_run']:.2f}×; "
             + ", ".join(f"{c[k]['over_run']:.2f}×" for k in held))
        )  # fmt: skip
    return rows


def report_rows(r: dict[str, Any]) -> list[tuple[str, str]]:
    """The figures as (measure, value) rows, for the table in the README."""
    tt, g, b = r["backends"]["test_track"], r["gradient"], r["batched"]
    rows = [
        ("CasADi reference: per run, per step",
         f"{tt['reference_run_s']:.3f} s, {tt['reference_us_per_step']:.0f} µs"),
        ("fast backend: per run, per step",
         f"{1e3 * tt['fast_run_s']:.1f} ms, {tt['fast_us_per_step']:.1f} µs"),
        ("backend speedup (reference / fast, per run)", f"{r['backend_speedup']:.0f}×"),
        ("fast vs reference: max |Δd|, relative ΔJ",
         f"{tt['max_abs_d_difference_m']:.1e} m, {tt['cost_rel_difference']:.1e}"),
        ("exact gradient of 5 weights: time, over one run",
         f"{1e3 * g['exact_s']:.1f} ms, {g['exact_over_run']:.2f}×"),
        ("central-difference gradient: time, over one run",
         f"{1e3 * g['central_difference_s']:.0f} ms, {g['central_over_run']:.1f}×"),
        ("exact vs central difference (log p): max error / max component",
         f"{g['max_rel_error']:.1e}"),
        (f"{b['weight_sets']} weight sets: separate, batched (1 thread), batched",
         f"{b['separate_s']:.2f} s, {b['batched_one_thread_s']:.2f} s, {b['batched_s']:.2f} s"),
        (f"population of {b['population']['weight_sets']} sets in lockstep (1 thread): per "
         "candidate-step, lone run's step, ratio (target ≤ 0.6×)",
         f"{b['population']['us_per_candidate_step']:.2f} µs, "
         f"{b['population']['lone_us_per_step']:.2f} µs, "
         f"{b['population']['per_candidate_over_lone']:.2f}×"),
        ("one UKF pass (19 sigma points)", f"{r['ukf_pass_s']:.2f} s"),
    ]  # fmt: skip
    if "held" in r:
        rows += held_rows(r["held"])
    if "beyond" in r:
        rows += beyond_rows(r["beyond"])
    for key, log in (("tune", "test_track"), ("tune_planted", "planted")):
        for method, t in r[key].items():
            rows.append(
                (f"{method} on {log}: wall, evaluations, cost",
                 f"{t['wall_s']:.2f} s, {t['evaluations']}, "
                 f"{t['cost_initial']:.4g} → {t['cost_final']:.4g}")
            )  # fmt: skip
    for method, t in r.get("tune_reference_paper_style", {}).items():
        rows.append(
            (f"{method}, paper-style on the CasADi reference (test_track): wall, evaluations, cost",
             f"{t['wall_s']:.1f} s, {t['evaluations']}, "
             f"{t['cost_initial']:.4g} → {t['cost_final']:.4g}")
        )  # fmt: skip
    if "campaign" in r:
        c = r["campaign"]
        rows.append(
            (f"campaign of {c['drives']} drives ({c['samples']} samples): one evaluation serial, "
             f"threaded ({c['threads']} threads), parallel efficiency",
             f"{c['serial_s']:.2f} s, {c['threaded_s']:.2f} s, {c['parallel_efficiency']:.2f}")
        )  # fmt: skip
    if "global" in r:
        rows += global_rows(r["global"])
    for factor, sc in r["scaling"].items():
        rows.append(
            (f"drive ×{factor} ({sc['samples']} samples): run, peak memory",
             f"{sc['run_s']:.3f} s, {sc['peak_mb']:.0f} MB")
        )  # fmt: skip
    if "import" in r:
        rows += import_rows(r)
    if "fleet" in r:
        rows += fleet_rows(r["fleet"])
    if "lm" in r:
        rows += lm_rows(r)
    if "startup" in r:
        rows += startup_rows(r)
    if "autoware" in r:
        from lattune_bench.autoware import report_rows as autoware_rows

        rows += autoware_rows(r)
    if "kpis" in r:
        from lattune_bench.kpis import report_rows as kpi_rows

        rows += kpi_rows(r)
    return rows


def global_rows(g: dict[str, Any]) -> list[tuple[str, str]]:
    rows = []
    for name in ("cmaes", "de", "starts"):
        t = g[name]
        label = "lm from 8 spread starts" if name == "starts" else name
        rows.append(
            (f"{label} on planted from the far start: evaluations, wall, cost (over planted)",
             f"{t['evaluations']}, {t['wall_s']:.1f} s, {t['cost_final']:.4g} "
             f"({t['over_planted']:.3f}×)")
        )  # fmt: skip
    t = g["test_track"]
    rows.append(
        (f"{t['method']} (default global) on test_track from p₀: evaluations, wall, cost",
         f"{t['evaluations']}, {t['wall_s']:.1f} s, "
         f"{t['cost_initial']:.4g} → {t['cost_final']:.4g}")
    )  # fmt: skip
    return rows


def print_report(r: dict[str, Any]) -> None:
    print("| measure | value |\n|---|---|")
    for label, value in report_rows(r):
        print(f"| {label} | {value} |".replace("|Δd|", "\\|Δd\\|"))


if __name__ == "__main__":
    raise SystemExit(main())
