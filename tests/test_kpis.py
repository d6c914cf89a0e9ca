"""The KPIs (lattune_core.explain.kpis) against the definitions of docs/kpis.md.

Every KPI is checked twice: against its closed form on drives whose answers are known (a
constant-curvature arc, a sine lane change; the samples are the formulas, no solver), and
against an independent plain-NumPy computation written here from the definitions, on
those drives and on a real bag from ``../shared/data/`` re-simulated in closed loop. The
standard errors are held to the spread of the KPIs over many realisations of an
autocorrelated signal.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from lattune_core.closed_loop import closed_loop
from lattune_core.components.paper_mpc.settings import P0, PlannerSettings
from lattune_core.drive import DriveLog
from lattune_core.explain.kpis import (
    KPIS,
    NAMES,
    Change,
    KpiOptions,
    KpiReport,
    Kpis,
    Motion,
    kpi_report,
    kpis_of,
    reversals,
    series_of,
    worst_drives,
)
from lattune_core.io import load
from lattune_core.io.import_settings import ImportSettings
from lattune_core.reference import ReferencePath
from lattune_core.sim import Trace

from cli_process import lattune
from conftest import fastest_backend

GAP = math.radians(1.0) / 16.0  # the default: 1° at the steering wheel, steer ratio 16
L = 2.8448  # the default wheelbase: a curvature component's gap is tan(GAP) / L


# --- the definitions, written again in plain NumPy -------------------------------------


def ref_heading(drive: DriveLog) -> np.ndarray:
    """θ_r at each sample, one np.interp per sample on the reference that applies."""
    out = []
    for k in range(drive.n_samples):
        ref = drive.references[int(drive.reference_index[k])]
        out.append(np.interp(drive.s[k], ref.s, ref.theta))
    return np.array(out)


def ref_p95(x: np.ndarray) -> float:
    """The 95th percentile of |x|: linear between the order statistics at rank 0.95 (n − 1)."""
    y = np.sort(np.abs(x))
    h = 0.95 * (y.size - 1)
    lo = math.floor(h)
    return float(y[lo] + (h - lo) * (y[min(lo + 1, y.size - 1)] - y[lo]))


def ref_reversals(x: np.ndarray, gap: float) -> int:
    """Sample by sample: a fall from the running peak (or rise from the trough) by more than
    the gap turns the trend; every turn after the first trend is a reversal."""
    count, trend, peak, trough = 0, 0, x[0], x[0]
    for v in x[1:]:
        peak, trough = max(peak, v), min(trough, v)
        if trend != -1 and peak - v > gap:
            count += trend == 1
            trend, trough = -1, v
        elif trend != 1 and v - trough > gap:
            count += trend == -1
            trend, peak = 1, v
    return count


def ref_jerk(t: np.ndarray, a: np.ndarray, w: float) -> np.ndarray:
    """(1/w) ∫ over [t − w, t] of the slope of a on each interval times its overlap."""
    slope = np.diff(a) / np.diff(t)
    out = []
    for k in np.flatnonzero(t >= t[0] + w):
        overlap = np.clip(np.minimum(t[1:], t[k]) - np.maximum(t[:-1], t[k] - w), 0.0, None)
        out.append(float(np.sum(slope * overlap)) / w)
    return np.array(out)


def ref_kpis(
    drives: list[DriveLog],
    states: list[np.ndarray] | None,
    steer_column: int | None,
    gap: float,
) -> dict[str, float | None]:
    """Every KPI pooled over the drives: a run's (``states``) or the recording's (None)."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("e", "psi", "rate", "ay", "j", "dd", "ds")}
    count, km = 0, 0.0
    for i, drive in enumerate(drives):
        x = states[i] if states is not None else None
        d = x[:, 0] if x is not None else drive.d
        theta = x[:, 1] if x is not None else drive.theta
        kappa = x[:, 2] if x is not None else drive.kappa
        if steer_column is None:
            steer, steer_rec = kappa, drive.kappa
        else:
            steer = x[:, steer_column] if x is not None else drive.steer
            steer_rec = drive.steer
        ay = drive.v**2 * kappa
        cols["e"].append(d)
        cols["psi"].append(
            np.arctan2(np.sin(theta - ref_heading(drive)), np.cos(theta - ref_heading(drive)))
        )
        cols["ay"].append(ay)
        cols["j"].append(ref_jerk(drive.t, ay, 0.5))
        if steer is not None:
            cols["rate"].append(np.diff(steer) / np.diff(drive.t))
            count += ref_reversals(steer, gap)
        if x is not None:
            cols["dd"].append(d - drive.d)
            if steer_rec is not None:
                cols["ds"].append(steer - steer_rec)
        km += float(np.trapezoid(drive.v, drive.t)) / 1000.0

    def pooled(key: str) -> np.ndarray | None:
        return np.concatenate(cols[key]) if len(cols[key]) == len(drives) else None

    def rms(key: str) -> float | None:
        x = pooled(key)
        return None if x is None else float(np.sqrt(np.mean(x**2)))

    def peak(key: str) -> float | None:
        x = pooled(key)
        return None if x is None else float(np.max(np.abs(x)))

    rate = pooled("rate")
    return {
        "lateral_error_rms": rms("e"),
        "lateral_error_p95": ref_p95(pooled("e")),
        "lateral_error_max": peak("e"),
        "heading_error_rms": rms("psi"),
        "heading_error_max": peak("psi"),
        "steering_rate_rms": rms("rate"),
        "steering_rate_max": peak("rate"),
        "steering_reversals_per_km": None if rate is None else count / km,
        "lateral_acceleration_max": peak("ay"),
        "lateral_acceleration_p95": ref_p95(pooled("ay")),
        "lateral_jerk_max": peak("j"),
        "lateral_jerk_rms": rms("j"),
        "d_rms_vs_recorded": rms("dd"),
        "steering_rms_vs_recorded": rms("ds"),
    }


def assert_values(got: dict[str, float | None], want: dict[str, float | None], rel: float) -> None:
    assert list(got) == list(NAMES)
    for name in NAMES:
        if want[name] is None:
            assert got[name] is None, name
        else:
            assert got[name] == pytest.approx(want[name], rel=rel, abs=1e-12), name


# --- drives with closed-form answers ----------------------------------------------------

V = 10.0  # m/s
DT = 0.01  # s: 0.5 s is 50 steps


def in_memory(
    t: np.ndarray,
    d: np.ndarray,
    theta: np.ndarray,
    kappa: np.ndarray,
    ref_theta: np.ndarray,
    ref_kappa: np.ndarray,
    steer: np.ndarray | None = None,
) -> DriveLog:
    """A drive at the constant speed V whose reference has a point at every sample."""
    s = V * t
    ref = ReferencePath(s=s, theta=ref_theta, kappa=ref_kappa)
    zeros = np.zeros(t.size, dtype=int)
    return DriveLog(t, s, np.full(t.size, V), d, theta, kappa, (ref,), zeros, steer=steer)


def trace(*columns: np.ndarray) -> Trace:
    states = np.column_stack(columns)
    return Trace(states, states[:-1, -1].copy(), np.empty(0, dtype=int))


K0, D0, PSI0 = 0.02, 0.1, 0.01  # the arc: curvature 1/m, offset m, heading error rad


def arc(steer: bool) -> tuple[DriveLog, Trace]:
    """20 s on a circle of 50 m radius: the run 0.1 m left of it with a heading error of
    0.01 rad at κ0; the recording 0.05 m left, κ 0.021 (δ 0.001 rad below the run's)."""
    t = np.arange(0.0, 20.0 + DT / 2, DT)
    ref_theta = K0 * V * t
    ones = np.ones_like(t)
    delta = math.atan(L * K0) * ones
    drive = in_memory(
        t, 0.05 * ones, ref_theta + PSI0, 0.021 * ones, ref_theta, K0 * ones,
        delta - 0.001 if steer else None,
    )  # fmt: skip
    last = delta if steer else np.zeros_like(t)
    return drive, trace(D0 * ones, ref_theta + PSI0, K0 * ones, last)


def arc_answers(steer: bool) -> dict[str, float | None]:
    """The arc's KPIs: the same with a steering angle (δ 0.001 rad off the recorded) and
    with curvature (κ 0.001 1/m off)."""
    return {
        "lateral_error_rms": D0, "lateral_error_p95": D0, "lateral_error_max": D0,
        "heading_error_rms": PSI0, "heading_error_max": PSI0,
        "steering_rate_rms": 0.0, "steering_rate_max": 0.0, "steering_reversals_per_km": 0.0,
        "lateral_acceleration_max": V**2 * K0, "lateral_acceleration_p95": V**2 * K0,
        "lateral_jerk_max": 0.0, "lateral_jerk_rms": 0.0,
        "d_rms_vs_recorded": 0.05, "steering_rms_vs_recorded": 0.001,
    }  # fmt: skip


T, KL = 5.0, 0.01  # the lane change: one period of curvature KL sin(2π t / T)
W = 2 * math.pi / T
C = V * KL / W  # heading error amplitude: ψ = C (1 − cos ωt)


def lane_change(steer: bool) -> tuple[DriveLog, Trace]:
    """One sine period of curvature on a straight reference, recorded as lane keeping
    (d, θ, κ, δ all 0): ψ = C(1 − cos ωt), d = V C (t − sin(ωt)/ω), a lane change of
    V C T = 3.98 m. The steering angle is DL sin(ωt)."""
    t = np.arange(0.0, T + DT / 2, DT)
    zero = np.zeros_like(t)
    drive = in_memory(t, zero, zero, zero, zero, zero, zero if steer else None)
    kappa = KL * np.sin(W * t)
    psi = C * (1 - np.cos(W * t))
    d = V * C * (t - np.sin(W * t) / W)
    last = DL * np.sin(W * t) if steer else np.zeros_like(t)
    return drive, trace(d, psi, kappa, last)


DL = 0.05  # rad: the lane change's steering amplitude (autoware_mpc)


def lane_change_answers(steer: bool) -> dict[str, float | None]:
    """The continuous-time answers (the samples differ from them by O(DT))."""
    amplitude = DL if steer else KL
    a_max = V**2 * KL
    w = 0.5
    jerk_peak = 2 * a_max * math.sin(W * w / 2) / w
    # j(t) = jerk_peak cos(ω(t − w/2)) on [w, T]: its mean square over that span
    lo, hi = w / 2, T - w / 2
    mean_cos2 = ((hi - lo) / 2 + (math.sin(2 * W * hi) - math.sin(2 * W * lo)) / (4 * W)) / (
        hi - lo
    )
    return {
        "lateral_error_rms": V * C / W * math.sqrt(4 * math.pi**2 / 3 + 2.5),
        "lateral_error_p95": V * C * (0.95 * T - math.sin(W * 0.95 * T) / W),
        "lateral_error_max": V * C * T,
        "heading_error_rms": C * math.sqrt(1.5),
        "heading_error_max": 2 * C,
        "steering_rate_rms": amplitude * W / math.sqrt(2),
        "steering_rate_max": amplitude * W,
        "steering_reversals_per_km": 2 / (V * T / 1000),
        "lateral_acceleration_max": a_max,
        "lateral_acceleration_p95": a_max * math.sin(0.95 * math.pi / 2),
        "lateral_jerk_max": jerk_peak,
        "lateral_jerk_rms": jerk_peak * math.sqrt(mean_cos2),
        "d_rms_vs_recorded": V * C / W * math.sqrt(4 * math.pi**2 / 3 + 2.5),
        "steering_rms_vs_recorded": amplitude / math.sqrt(2),
    }


CASES = [
    pytest.param(arc, arc_answers, "paper_mpc", id="arc-paper"),
    pytest.param(arc, arc_answers, "autoware_mpc", id="arc-autoware"),
    pytest.param(lane_change, lane_change_answers, "paper_mpc", id="lane-change-paper"),
    pytest.param(lane_change, lane_change_answers, "autoware_mpc", id="lane-change-autoware"),
]


@pytest.mark.parametrize(("make", "answers", "component"), CASES)
def test_closed_form_drives(make, answers, component) -> None:
    steer = component == "autoware_mpc"
    drive, run = make(steer)
    report = kpi_report([drive], [run], [run], component)
    # the closed forms are of continuous time: 501 samples miss them by O(DT)
    assert_values(report.tuned.values, answers(steer), rel=1e-2)
    gap = GAP if steer else math.tan(GAP) / L
    want = ref_kpis([drive], [run.states], 3 if steer else None, gap)
    assert_values(report.tuned.values, want, rel=1e-12)
    assert report.tuned.units["steering_rate_rms"] == ("rad/s" if steer else "1/(m·s)")
    assert report.tuned.units["steering_rms_vs_recorded"] == ("rad" if steer else "1/m")


def test_the_recording_row_is_the_recordings_own_motion() -> None:
    """The arc's recording: its own offset, heading error and κ (no comparison with itself);
    without a steering report, autoware_mpc's recording has no steering KPIs."""
    drive, run = arc(steer=False)
    paper = kpi_report([drive], [run], [run], "paper_mpc").recorded.values
    assert_values(paper, ref_kpis([drive], None, None, math.tan(GAP) / L), rel=1e-12)
    assert paper["lateral_error_rms"] == pytest.approx(0.05)
    assert paper["lateral_acceleration_max"] == pytest.approx(V**2 * 0.021)
    assert paper["d_rms_vs_recorded"] is None
    autoware = kpi_report([drive], [run], [run], "autoware_mpc").recorded.values
    missing = {"steering_rate_rms", "steering_rate_max", "steering_reversals_per_km"}
    assert {n for n, v in autoware.items() if v is None} == missing | {
        "d_rms_vs_recorded",
        "steering_rms_vs_recorded",
    }


def test_reversals_count_changes_larger_than_the_gap() -> None:
    """A zigzag of known swings: only those larger than the gap turn the count."""
    x = np.array([0.0, 1.0, 0.5, 2.0, -1.0, -0.2, -0.9, 3.0, 2.1])
    assert reversals(x, 0.75) == ref_reversals(x, 0.75) == 3  # 2.0, -1.0, 3.0 (back 0.9)
    assert reversals(x, 0.6) == ref_reversals(x, 0.6) == 5  # and -0.2, -0.9 (back 0.7)
    assert reversals(x, 0.4) == ref_reversals(x, 0.4) == 7  # and 1.0 (back 0.5), 0.5
    assert reversals(x, 4.0) == ref_reversals(x, 4.0) == 0  # 3.0 − (−1.0) is not more
    sine = 0.3 * GAP * np.sin(np.linspace(0, 4 * np.pi, 400))  # swings of 0.6 gap: none
    assert reversals(sine, GAP) == 0
    # swings of 1.2 gap: the first fall sets the direction, then −A → +A and +A → −A turn
    assert reversals(2 * sine, GAP) == ref_reversals(2 * sine, GAP) == 2


def test_steering_wheel_gap_and_ratio() -> None:
    """1° at the steering wheel over the ratio, or a gap given at the road wheel (ratio 1)."""
    assert KpiOptions().road_wheel_gap == pytest.approx(GAP)
    assert KpiOptions(reversal_gap_deg=2.0, steer_ratio=1.0).road_wheel_gap == math.radians(2)
    assert KpiOptions().gap(curvature=True) == pytest.approx(math.tan(GAP) / L)
    # δ: 0 → DL → −DL → 0, DL = 0.05 rad = 2.86° at the road wheel, over 0.05 km
    drive, run = lane_change(steer=True)

    def per_km(gap_deg: float) -> float | None:
        options = KpiOptions(reversal_gap_deg=gap_deg, steer_ratio=1.0)
        return kpi_report([drive], [run], [run], "autoware_mpc", options).tuned.values[
            "steering_reversals_per_km"
        ]

    assert per_km(2.0) == pytest.approx(2 / 0.05)  # both turns
    # the first rise (2.86°) is less than the gap: the fall sets the direction, and the
    # last rise (2.86°) comes back too little
    assert per_km(3.0) == 0.0


def test_a_failed_run_has_no_kpis() -> None:
    drive, run = arc(steer=False)
    states = run.states.copy()
    states[100:] = np.nan
    failed = Trace(states, run.inputs, run.softened, "sample 100: diverged")
    report = kpi_report([drive], [run], [failed], "paper_mpc")
    assert all(v is None for v in report.tuned.values.values())
    assert all(c.within_noise is None for c in report.changes.values())
    assert report.start.values["lateral_error_rms"] == pytest.approx(D0)


# --- a real bag ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def turtlebot(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> list[DriveLog]:
    """The real Nav2 TurtleBot bag, imported with its own /odom track as the reference CSV
    (as test_ros2_import does): five segments at about 10 Hz, uneven sample spacing."""
    sys.path.insert(0, str(Path(__file__).parent))
    from test_ros2_import import load_odometry_track

    bag = shared_data / "ros2-real" / "nav2_turtlebot.mcap"
    csv = tmp_path_factory.mktemp("kpis") / "route.csv"
    csv.write_text("x,y,speed\n" + "".join(f"{x},{y},0.5\n" for x, y in load_odometry_track(bag)))
    return load(bag, settings=ImportSettings(reference_csv=str(csv), min_speed=0.1))


def test_real_bag_pooled_over_its_segments(turtlebot: list[DriveLog]) -> None:
    """The recording and two closed loops (p₀, and w_d ten times larger) of every segment,
    pooled: each KPI as the plain-NumPy definitions give it."""
    assert len(turtlebot) > 1 and len({float(x) for x in np.round(np.diff(turtlebot[0].t), 3)}) > 1
    backend = fastest_backend()
    start = [closed_loop(d, PlannerSettings(), P0, backend=backend) for d in turtlebot]
    tuned_p = P0 * np.array([10.0, 1, 1, 1, 1])
    tuned = [closed_loop(d, PlannerSettings(), tuned_p, backend=backend) for d in turtlebot]
    assert all(r.ok for r in start + tuned)
    report = kpi_report(turtlebot, start, tuned, "paper_mpc")
    gap = math.tan(GAP) / L
    for row, runs in ((report.start, start), (report.tuned, tuned)):
        assert_values(row.values, ref_kpis(turtlebot, [r.states for r in runs], None, gap), 1e-12)
    assert_values(report.recorded.values, ref_kpis(turtlebot, None, None, gap), 1e-12)
    assert report.recorded.values["steering_reversals_per_km"] > 0


def test_series_of_names_the_component_channels() -> None:
    _, run = arc(steer=True)
    assert list(series_of(run, "autoware_mpc")) == ["d", "theta", "kappa", "steer"]
    assert list(series_of(run, "paper_mpc")) == ["d", "theta", "kappa", "kappa_dot"]
    np.testing.assert_array_equal(series_of(run, "paper_mpc")["kappa"], run.states[:, 2])


# --- the sampling uncertainty -------------------------------------------------------------


def ar1(rng: np.random.Generator, n: int, phi: float) -> np.ndarray:
    """A stationary AR(1) series of unit variance: τ = (1 + φ)/(1 − φ)."""
    e = rng.standard_normal(n) * math.sqrt(1 - phi**2)
    x = np.empty(n)
    x[0] = rng.standard_normal()
    for k in range(1, n):
        x[k] = phi * x[k - 1] + e[k]
    return x


def motion(t: np.ndarray, d: np.ndarray) -> Motion:
    zero = np.zeros_like(t)
    return Motion(t, np.ones_like(t), d, zero, zero, None, True)


@pytest.mark.parametrize("name", ["lateral_error_rms", "lateral_error_p95", "lateral_error_max"])
def test_standard_errors_match_the_spread_over_realisations(name: str) -> None:
    """200 realisations of an AR(1) offset (φ 0.9): the mean standard error the KPI reports
    from one realisation is within 35 % of the spread of the KPI across them; the same
    statistic's error with every sample counted as independent (n_eff = n) is 1.5 to 3
    times too small."""
    (kpi,) = [k for k in KPIS if k.name == name]
    rng = np.random.default_rng(7)
    t = np.arange(2000) * 0.1
    values, errors, independent = [], [], []
    for _ in range(200):
        d = ar1(rng, t.size, 0.9)
        kpis = kpis_of([motion(t, d)])
        values.append(kpis.values[name])
        errors.append(kpis.std_errors[name])
        independent.append(kpi.statistic([d], float(t.size))[1])
    spread = float(np.std(values, ddof=1))
    assert float(np.mean(errors)) == pytest.approx(spread, rel=0.35)
    assert float(np.mean(independent)) < spread / 1.4


def test_a_change_within_the_noise_is_marked() -> None:
    """Start and tuned as two independent realisations of one process: the change is within
    the noise for about 95 % of seeds; a 10 % larger offset on the same samples is not."""
    t = np.arange(2000) * 0.1
    within = []
    for seed in range(100):
        rng = np.random.default_rng(seed)
        drive = in_memory(t, *(np.zeros_like(t),) * 5)
        a, b = ar1(rng, t.size, 0.9), ar1(rng, t.size, 0.9)
        zero = np.zeros_like(t)
        report = kpi_report(
            [drive], [trace(a, zero, zero, zero)], [trace(b, zero, zero, zero)], "paper_mpc"
        )
        within.append(report.changes["lateral_error_rms"].within_noise)
        if seed == 0:
            scaled = kpi_report(
                [drive],
                [trace(a, zero, zero, zero)],
                [trace(1.1 * a, zero, zero, zero)],
                "paper_mpc",
            )
            change = scaled.changes["lateral_error_rms"]
            assert change.percent == pytest.approx(10.0) and change.within_noise is False
    assert 88 <= sum(within) <= 100


# --- the result document and the batch table ----------------------------------------------


@pytest.fixture(scope="module")
def batch_run(tmp_path_factory: pytest.TempPathFactory, test_track_path: Path):
    out = tmp_path_factory.mktemp("kpis") / "result.json"
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("COLUMNS", "80")  # the command's stdout is a file: $COLUMNS wide
        proc = lattune(
            "--batch", str(test_track_path), "--tuner", "lm", "--out", str(out),
            "--max-iter", "2", "--backend", fastest_backend(),
        )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return proc, json.loads(out.read_text())


def test_the_document_has_the_runs_kpis(batch_run, test_track: DriveLog) -> None:
    """The ``kpis`` section and each drive's are the KPIs of the start and tuned weights'
    runs, re-simulated here from the document's weights."""
    _, doc = batch_run
    section = doc["kpis"]
    assert set(section) >= {"start", "tuned", "recorded", "units", "definitions"}
    assert list(section["units"]) == list(NAMES) == [k.name for k in KPIS]
    assert doc["drives"][0]["kpis"]["tuned"] == section["tuned"]
    backend = fastest_backend()
    runs = [
        closed_loop(
            test_track, PlannerSettings(), np.array(list(doc[key].values())), backend=backend
        )
        for key in ("initial_weights", "weights")
    ]
    for row, run in zip(("start", "tuned"), runs, strict=True):
        want = ref_kpis([test_track], [run.states], None, math.tan(GAP) / L)
        got = {k: section[row][k] for k in NAMES}
        assert_values(got, want, rel=1e-9)
    assert section["change"]["lateral_error_rms"]["within_noise"] in (True, False)


def test_the_batch_table_fits_80_columns(batch_run) -> None:
    proc, doc = batch_run
    lines = proc.stdout.splitlines()
    top = next(i for i, line in enumerate(lines) if line.strip() == "KPIs")
    table = lines[top : top + 3 + len(NAMES) + 1]
    assert max(len(line) for line in table) <= 80
    for name in NAMES:  # each KPI whole on one row, with its tuned value
        (row,) = [line for line in table if line.startswith(name + " ")]
        value = doc["kpis"]["tuned"][name]
        assert (f"{value:.3g}" if value is not None else "—") in row


def test_a_campaign_pools_its_training_drives(tmp_path: Path) -> None:
    """Two planted roads tuned on, a third held out: the top-level ``kpis`` pool the training
    drives, ``validation.kpis`` the held-out one, and every drive carries its own, each as
    the definitions give it from runs re-simulated here at the document's weights."""
    from lattune_bench.samples import build_planted_campaign
    from lattune_core.io import write_drive_log

    drives = build_planted_campaign(3, 30.0, seed=7)
    paths = [tmp_path / f"road{i}.mcap" for i in range(3)]
    for drive, path in zip(drives, paths, strict=True):
        write_drive_log(path, drive)
    out = tmp_path / "r.json"
    proc = lattune(
        "--batch", paths[0], "--batch", paths[1], "--validate", paths[2], "--tuner", "lm",
        "--max-iter", "1", "--backend", fastest_backend(), "--out", out,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    loaded = [load(path)[0] for path in paths]
    gap = math.tan(GAP) / L
    for row, key in (("start", "initial_weights"), ("tuned", "weights")):
        weights = np.array(list(doc[key].values()))
        states = [
            closed_loop(d, PlannerSettings(), weights, backend=fastest_backend()).states
            for d in loaded
        ]
        assert_values(doc["kpis"][row], ref_kpis(loaded[:2], states[:2], None, gap), 1e-9)
        assert_values(
            doc["validation"]["kpis"][row], ref_kpis(loaded[2:], states[2:], None, gap), 1e-9
        )
        for i, entry in enumerate(doc["drives"]):
            assert_values(entry["kpis"][row], ref_kpis([loaded[i]], [states[i]], None, gap), 1e-9)
    assert_values(doc["kpis"]["recorded"], ref_kpis(loaded[:2], None, None, gap), 1e-9)
    # the drive each KPI got worst on: the largest rise outside the noise, training drives
    for name in NAMES:
        rises = [
            (c["percent"], e["path"])
            for e in doc["drives"][:2]
            if (c := e["kpis"]["change"][name])["percent"] is not None
            and c["percent"] > 0
            and not c["within_noise"]
        ]
        worst = doc["kpis"]["worst_drive"][name]
        if rises:
            assert (worst["percent"], worst["path"]) == max(rises)
        else:
            assert worst is None


def test_the_worst_drive_is_the_largest_rise_outside_the_noise() -> None:
    """Three drives: the jerk rose on all, most on the first but within its noise there,
    so the second is flagged; the lateral error fell or is unknown on all: none."""
    kpis = Kpis(dict.fromkeys(NAMES, 1.0), dict.fromkeys(NAMES, 0.0), {})
    none = Change(None, None, None, None)

    def report(jerk: Change, error: Change) -> KpiReport:
        changes = dict.fromkeys(NAMES, none)
        changes |= {"lateral_jerk_max": jerk, "lateral_error_rms": error}
        return KpiReport(kpis, kpis, kpis, changes)

    reports = [
        report(Change(0.2, 20.0, 0.5, True), Change(-0.04, -4.0, 0.01, False)),
        report(Change(0.12, 12.0, 0.01, False), Change(-0.01, -1.0, 0.01, False)),
        report(Change(0.03, 3.0, 0.01, False), none),
    ]
    worst = worst_drives(reports)
    assert worst["lateral_jerk_max"] == {"drive": 1, "percent": 12.0}
    assert worst["lateral_error_rms"] is None
