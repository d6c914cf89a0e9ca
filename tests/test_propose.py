"""The set-up's proposal for a recording: the component whose kind the drives are (each
component says it), its parameter file found near the log, and the plant the import fitted."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from lattune_core.components import get_component, register, unregister
from lattune_core.components.propose import fitted_plant, matching, nearby_params, propose
from lattune_core.io import load
from lattune_core.io.actuator import kept_fit
from lattune_core.io.ros2 import import_drive

from conftest import SAMPLES

AUTOWARE_DEFAULTS = SAMPLES / "autoware" / "lateral_controller_defaults.param.yaml"


@pytest.fixture(scope="module")
def autoware_bag(tmp_path_factory: pytest.TempPathFactory, autoware_sample) -> Path:
    """The Autoware sample bag in a folder of its own, a vehicle file and the controller's
    defaults beside it (only the controller's is its parameter file)."""
    shared = autoware_sample(15.0)[1].parent
    folder = tmp_path_factory.mktemp("aw")
    bag = shutil.copytree(shared, folder / shared.name)
    (folder / "vehicle_info.param.yaml").write_text("/**:\n  ros__parameters:\n    x: 1\n")
    shutil.copyfile(AUTOWARE_DEFAULTS, folder / "lateral.param.yaml")
    return bag


def test_each_recording_matches_its_own_component_only(test_track, autoware_bag: Path) -> None:
    apollo = load(SAMPLES / "apollo_lqr.record")
    aw = [import_drive(autoware_bag)]
    assert [name for name, _ in matching([test_track])] == ["paper_mpc"]
    assert [name for name, _ in matching(apollo)] == ["apollo_lqr"]
    ((name, reason),) = matching(aw)
    assert name == "autoware_mpc"
    assert reason == "the bag has a steering report and a control command"


NAV2 = SAMPLES / "nav2_twin"


def test_a_nav2_bag_is_the_paper_planners_and_no_other_kind_is(
    test_track, autoware_bag: Path
) -> None:
    """A planner's Path and the poses that followed it, without steering report or control
    command: the paper planner plans such paths. It takes no Autoware bag nor Apollo record,
    and a Path bag with a steering report (a car another controller steered) is left alone."""
    (nav2,) = load(NAV2)
    assert nav2.metadata["import_reference"].startswith("/plan (nav_msgs/msg/Path, ")
    reason = (
        "the bag has a planner's path and the poses that followed it, "
        "no steering report or control command"
    )
    assert matching([nav2]) == [("paper_mpc", reason)]
    assert [name for name, _ in matching([import_drive(autoware_bag)])] == ["autoware_mpc"]
    assert [name for name, _ in matching(load(SAMPLES / "apollo_lqr.record"))] == ["apollo_lqr"]
    steered = dataclasses.replace(nav2, steer=nav2.kappa * 2.7)
    assert matching([steered]) == []
    commanded = {**nav2.metadata, "import_actuator_fit": "{}"}
    assert matching([dataclasses.replace(nav2, metadata=commanded)]) == []
    # a campaign of both of the planner's kinds says both reasons, once each
    both = get_component("paper_mpc").match([test_track, nav2, nav2])
    assert both == f"the drive is in lattune's own layout; {reason}"
    proposal = propose([nav2], NAV2, "autoware_mpc")
    assert (proposal.component, proposal.component_reason) == ("paper_mpc", reason)
    assert not proposal.matched and proposal.params is None and proposal.plant is None


def test_a_drive_without_a_control_command_is_not_autowares(autoware_bag: Path) -> None:
    drive = import_drive(autoware_bag)
    meta = {k: v for k, v in drive.metadata.items() if k != "import_actuator_fit"}
    spec = get_component("autoware_mpc")
    assert spec.match([drive]) is not None
    assert spec.match([dataclasses.replace(drive, metadata=meta)]) is None
    assert spec.match([dataclasses.replace(drive, steer=None)]) is None  # no steering report


def test_an_autoware_bag_proposes_its_component_file_and_fitted_plant(autoware_bag: Path) -> None:
    drives = [import_drive(autoware_bag)]
    fit = kept_fit(drives[0].metadata)
    assert fit is not None
    proposal = propose(drives, autoware_bag / "autoware_mpc.mcap", "paper_mpc")
    assert proposal.component == "autoware_mpc"
    # the vehicle file of the same suffix is not the controller's: its format refuses it
    assert proposal.params == autoware_bag.parent / "lateral.param.yaml"
    assert proposal.params_reason == "lateral.param.yaml found beside the log"
    plant = proposal.plant
    assert plant is not None and plant.model == "delay_lag"
    assert (plant.delay_s, plant.tau_s) == (round(fit.delay_s, 3), round(fit.tau_s, 4))
    assert plant.rate_limit == get_component("autoware_mpc").default_plant.rate_limit
    assert f"(R² {fit.r2:.4f})" in proposal.plant_reason
    assert f"dead time {fit.delay_s:.2f} s" in proposal.plant_reason


def test_the_current_component_is_kept_when_it_matches(test_track) -> None:
    kept = propose([test_track], SAMPLES / "test_track.mcap", "paper_mpc")
    assert (kept.component, kept.params, kept.plant) == (None, None, None)
    assert kept.matched
    back = propose([test_track], SAMPLES / "test_track.mcap", "autoware_mpc")
    assert back.component == "paper_mpc" and back.component_reason and not back.matched


def test_an_apollo_record_proposes_the_control_conf_in_the_folder_beside_it() -> None:
    drives = load(SAMPLES / "apollo_lqr.record")
    proposal = propose(drives, SAMPLES / "apollo_lqr.record", "paper_mpc")
    assert proposal.component == "apollo_lqr"
    # vehicle_param.pb.txt lies beside it too, and is refused as a control conf
    assert proposal.params == SAMPLES / "apollo" / "control_conf.pb.txt"
    assert proposal.params_reason == "apollo/control_conf.pb.txt found beside the log"
    assert proposal.plant is None and fitted_plant("apollo_lqr", drives) is None


def test_no_file_is_proposed_for_a_component_without_a_format(tmp_path: Path) -> None:
    (tmp_path / "x.param.yaml").write_text("")
    assert nearby_params("paper_mpc", tmp_path / "log.mcap") is None
    assert nearby_params("autoware_mpc", tmp_path / "log.mcap") is None  # unreadable


def test_a_component_that_says_nothing_of_drives_is_kept(test_track) -> None:
    """A plugin without a match, chosen by hand, is not switched for the paper planner."""
    plugin = dataclasses.replace(get_component("paper_mpc"), name="quiet_plugin", matches=None)
    register(plugin)
    try:
        kept = propose([test_track], SAMPLES / "test_track.mcap", "quiet_plugin")
        assert kept.component is None and not kept.matched
        assert "quiet_plugin" not in dict(matching([test_track]))
    finally:
        unregister("quiet_plugin")
