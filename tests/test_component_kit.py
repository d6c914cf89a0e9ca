"""The conformance kit (lattune_core.testing): it passes for the built-in components, and
on a component broken on purpose it fails naming the promise that component breaks."""

from __future__ import annotations

import dataclasses
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from lattune_core.components import Component, register, unregister
from lattune_core.components.autoware_mpc import COMPONENT as AUTOWARE
from lattune_core.components.autoware_mpc.port import MpcSettings
from lattune_core.components.paper_mpc import COMPONENT as PAPER
from lattune_core.drive import DriveLog
from lattune_core.testing import BrokenPromise, check_component

ROOT = Path(__file__).resolve().parents[1]
AUTOWARE_PARAMS = ROOT / "sample_logs/autoware/lateral_controller_defaults.param.yaml"

# Backends and a parameter file broken each in one way, around the built-in ones: what a
# plugin author's mistakes look like to the kit.
BROKEN = '''
import dataclasses
import numpy as np
from lattune_core.backends import Backend
from lattune_core.components.autoware_mpc.param_file import FORMAT as PARAMS
from lattune_core.components.paper_mpc.fast import BACKEND as PAPER

_rng = np.random.default_rng()

def _noisy(drive, sim, theta, stop):
    trace = PAPER.run(drive, sim, theta, stop)
    return dataclasses.replace(trace, states=trace.states + 1e-12 * _rng.standard_normal())

def _short(drive, sim, theta, stop):
    trace = PAPER.run(drive, sim, theta, stop)
    return dataclasses.replace(trace, states=trace.states[:-1])

def _doubled(drive, sim, thetas, stop):
    return [(trace, 1.5 * sens) for trace, sens in PAPER.sensitivities(drive, sim, thetas, stop)]

def _drifting(drive, sim, k, states, thetas):
    states, failed = PAPER.step(drive, sim, k, states, thetas)
    return states + 1e-6, failed

def _unstoppable(drive, sim, theta, stop):
    return PAPER.run(drive, sim, theta, None)

def listed_checks(drive, sim, trace):
    return ["a note in a list"], None

def cold():
    raise RuntimeError("the compiler is not installed")

def stray_schedules(settings):
    from lattune_core.components import GainSchedule
    return [GainSchedule("w over v", (5.0, 10.0), ("w_d", "w_x"))]

def reversed_scale(settings):
    return -1.0

NOISY = Backend(name="noisy", run=_noisy)
UNSTOPPABLE = Backend(name="unstoppable", run=_unstoppable)
SHORT = Backend(name="short", run=_short)
DOUBLED = Backend(name="doubled", run=PAPER.run, sensitivities=_doubled)
DRIFTING = Backend(name="drifting", run=PAPER.run, step=_drifting)

class _Stale:
    """Renders the file it started from, whatever the tuned values."""
    suffixes = PARAMS.suffixes
    description = "a file that forgets what it was told"
    read = PARAMS.read

    def render(self, template, values, provenance):
        return PARAMS.render(template, {}, provenance)

STALE = _Stale()
'''


@pytest.fixture
def broken(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """The module of broken parts on ``sys.path``; names registered in the list go after."""
    (tmp_path / "broken_parts.py").write_text(textwrap.dedent(BROKEN))
    monkeypatch.syspath_prepend(str(tmp_path))
    names: list[str] = []
    yield names
    for name in names:
        unregister(name)


def variant(names: list[str], base: Component, name: str, **changes: object) -> Component:
    component = dataclasses.replace(base, name=name, **changes)
    register(component)
    names.append(name)
    return component


def test_the_paper_planner_keeps_every_promise_it_makes(planted: DriveLog) -> None:
    report = check_component("paper_mpc", planted)
    assert report.checked == [
        "found by name", "declared hooks", "warm-up", "determinism", "stoppable",
        "trace shapes", "checks", "named series", "config round trip", "sensitivities",
        "one-step function", "pickling",
    ]  # fmt: skip
    assert list(report.skipped) == ["parameter file round trip"]
    assert report.notes == []


# The command kept double: the node's float32 cast moves the run in steps of ~1e-8 rad,
# which central differences of a weight that barely moves it (heading_error) see.
DOUBLE = MpcSettings(float32_command=False)


def test_autoware_keeps_every_promise_it_makes_its_parameter_file_too(planted: DriveLog) -> None:
    """With Autoware's file as shipped: its osqp, which the fast backend solves too."""
    report = check_component("autoware_mpc", planted, params=AUTOWARE_PARAMS, settings=DOUBLE)
    assert "sensitivities" in report.checked
    assert "parameter file round trip" in report.checked
    assert report.skipped == {"one-step function": "the fast backend has none"}


def test_apollos_lqr_keeps_every_promise_it_makes_its_conf_too() -> None:
    """With Apollo's shipped control_conf.pb.txt as the parameter file, on a drive from 2 to
    11 m/s, where every speed's Riccati solve runs all its 150 iterations. Faster, the
    solve stops by its eps rule after fewer iterations, a count that moves with the
    weights: the run is then piecewise smooth in them, and central differences across a
    change of count are not its derivative (the sensitivities are, within each piece).
    Checked where matrix_q[1] and [3] are off their 0."""
    from apollo_drives import speed_sweep

    from lattune_core.components.apollo_lqr import COMPONENT as APOLLO

    samples = Path(__file__).resolve().parents[1] / "sample_logs" / "apollo"
    at = dict(zip(APOLLO.weight_names, APOLLO.p0, strict=True)) | {
        "matrix_q_1": 0.01,
        "matrix_q_3": 0.02,
    }
    theta = np.array([at[name] for name in APOLLO.weight_names])
    drive = speed_sweep(6.0, 2.0, 11.0)
    report = check_component(
        "apollo_lqr",
        drive,
        params=samples / "control_conf.pb.txt",
        theta=theta,
        vehicle=samples / "vehicle_param.pb.txt",
    )
    kept = {"sensitivities", "config round trip", "pickling", "parameter file round trip"}
    assert kept | {"declared hooks", "vehicle file"} <= set(report.checked)
    assert report.skipped == {"one-step function": "the fast backend has none"}


def test_with_no_file_given_the_file_the_component_ships_is_round_tripped(
    planted: DriveLog,
) -> None:
    """Autoware's format renders its shipped defaults without a template: that file is the
    one checked (and an export with no --params is written into it)."""
    report = check_component("autoware_mpc", planted, settings=DOUBLE)
    assert "parameter file round trip" in report.checked


@pytest.mark.parametrize(
    ("backend", "changes", "promise", "says"),
    [
        ("noisy", {}, "determinism", "two runs of the same θ gave different states"),
        ("unstoppable", {}, "stoppable", "run ran to its end although should_stop said stop"),
        ("fast", {"warmup": "broken_parts:cold"}, "warm-up", "the compiler is not installed"),
        (
            "fast",
            {"checks": "broken_parts:listed_checks"},
            "checks",
            "its notes must be a tuple of strings, not ['a note in a list']",
        ),
        ("short", {}, "trace shapes", "states are (499, 4), the drive's 500 samples"),
        ("doubled", {}, "sensitivities", "times theirs"),
        ("drifting", {}, "one-step function", "off the run's state at"),
        (
            "fast",
            {"series": {"d": 0, "theta": 1, "kappa": 2, "kappa_dot": 4}},
            "named series",
            "series 'kappa_dot' is column 4 of a trace of 4",
        ),
        (
            "fast",
            {"gain_schedules": "broken_parts:stray_schedules"},
            "declared hooks",
            "gain schedule 'w over v': speeds (5.0, 10.0) for ('w_d', 'w_x')",
        ),
        (
            "fast",
            {"steer_scale": "broken_parts:reversed_scale"},
            "declared hooks",
            "its steering scale is -1.0 rad per unit",
        ),
        (
            "fast",
            {"series": {"d": 0, "theta": 2, "kappa": 1}},
            "named series",
            "channel 'theta' compares column 1 with the recorded theta, but series 'theta' is",
        ),
    ],
)
def test_a_broken_component_fails_naming_the_promise_it_breaks(
    broken: list[str], planted: DriveLog, backend: str, changes: dict, promise: str, says: str
) -> None:
    backends = dict(PAPER.backends)
    if backend != "fast":
        backends[backend] = f"broken_parts:{backend.upper()}"
    component = variant(broken, PAPER, f"broken_{promise.replace(' ', '_')}",
                        backends=backends, **changes)  # fmt: skip
    with pytest.raises(BrokenPromise) as caught:
        check_component(component, planted, backend=backend)
    assert caught.value.promise == promise
    assert isinstance(caught.value, AssertionError)
    assert str(caught.value).startswith(f"{component.name} breaks its promise '{promise}': ")
    assert says in str(caught.value)


def test_the_kit_notes_a_component_dask_workers_cannot_find(
    broken: list[str], planted: DriveLog
) -> None:
    """A run-time record passes, but is said to be unknown to other processes."""
    component = variant(broken, PAPER, "runtime_copy")
    report = check_component(component, planted)
    assert "pickling" in report.checked
    assert report.notes == [
        "registered at run time, not as an entry point: Dask workers will not find it"
    ]


def test_a_record_the_registry_does_not_know_is_refused(planted: DriveLog) -> None:
    stranger = dataclasses.replace(PAPER, name="stranger")
    with pytest.raises(BrokenPromise, match="'found by name': the registry does not know it"):
        check_component(stranger, planted)


def test_a_parameter_file_that_forgets_the_tuned_values_is_caught(
    broken: list[str], planted: DriveLog
) -> None:
    component = variant(broken, AUTOWARE, "stale_file", parameter_file="broken_parts:STALE")
    with pytest.raises(BrokenPromise) as caught:
        check_component(component, planted, params=AUTOWARE_PARAMS, settings=DOUBLE)
    assert caught.value.promise == "parameter file round trip"
    assert "rendered with {'lat_error': " in str(caught.value)
