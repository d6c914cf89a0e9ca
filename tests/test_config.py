"""Config files and option dataclasses: one strict coercion from type hints, and round trips."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from lattune_core.components.paper_mpc.settings import PlannerSettings
from lattune_core.config import TuningConfig, config_from_dict, load_config, save_config
from lattune_core.errors import ConfigError
from lattune_core.options import coerce, option_specs
from lattune_core.tuning import available_tuners, make_options


@dataclass(frozen=True)
class Example:
    count: int = field(default=3, metadata={"help": "how many"})
    scale: float = field(default=1.0, metadata={"help": "how big"})
    rule: Literal["a", "b"] = field(default="a", metadata={"help": "which rule"})
    flag: bool = field(default=False, metadata={"help": "whether"})
    pair: tuple[float, float] = field(default=(0.0, 1.0), metadata={"help": "two numbers"})
    many: tuple[int, ...] = field(default=(), metadata={"help": "any number of integers"})

    def __post_init__(self) -> None:
        if self.count < 0:
            raise ValueError("count must not be negative")


def test_option_specs_read_kinds_choices_defaults_and_help() -> None:
    specs = {spec.name: spec for spec in option_specs(Example)}
    assert list(specs) == ["count", "scale", "rule", "flag", "pair", "many"]
    assert (specs["count"].kind, specs["count"].default, specs["count"].help) == (
        int,
        3,
        "how many",
    )
    assert specs["rule"].kind is str and specs["rule"].choices == ("a", "b")
    assert specs["scale"].choices is None
    assert (specs["pair"].kind, specs["pair"].item) == (tuple, float)
    assert (specs["many"].kind, specs["many"].item) == (tuple, int)


def test_coerce_converts_what_is_safe_and_keeps_post_init_rules() -> None:
    value = coerce(Example, {"scale": 2, "pair": [1, 2], "many": [4, 5], "rule": "b"}, "ex")
    assert value == Example(scale=2.0, pair=(1.0, 2.0), many=(4, 5), rule="b")
    assert isinstance(value.scale, float) and isinstance(value.pair[0], float)
    with pytest.raises(ConfigError, match=r"^ex: count must not be negative"):
        coerce(Example, {"count": -1}, "ex")


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ({"count": 3.0}, r"ex\.count must be an integer, got 3\.0 \(write 3"),
        ({"count": True}, r"ex\.count must be an integer, got True"),
        ({"scale": "1"}, r"ex\.scale must be a number, got '1'"),
        ({"scale": False}, r"ex\.scale must be a number"),
        ({"flag": 1}, r"ex\.flag must be true or false, got 1"),
        ({"rule": "c"}, r"ex\.rule must be one of 'a', 'b', got 'c'"),
        ({"pair": [1.0]}, r"ex\.pair must be a list of 2 numbers"),
        ({"pair": [1.0, "x"]}, r"ex\.pair\[1\] must be a number, got 'x'"),
        ({"many": [1, 2.5]}, r"ex\.many\[1\] must be an integer"),
        ({"nope": 1}, r"ex: unknown option\(s\) nope; known: count, scale"),
    ],
)
def test_coerce_refuses_values_of_the_wrong_type_naming_where(mapping, message) -> None:
    with pytest.raises(ConfigError, match=message):
        coerce(Example, mapping, "ex")


def test_every_tuner_option_has_help_and_choice_options_list_their_values() -> None:
    choice_names = {"step_rule", "method", "gradient"}
    for name, spec in available_tuners().items():
        for option in option_specs(spec.options):
            assert option.help and "\n" not in option.help, (name, option.name)
            if option.name in choice_names:
                assert option.choices, (name, option.name)
                for choice in option.choices:  # every listed value is accepted
                    make_options(name, {option.name: choice})
    for option in option_specs(PlannerSettings):
        assert option.help, option.name


def test_planner_and_tuner_values_are_type_checked() -> None:
    with pytest.raises(ConfigError, match=r"planner\.horizon must be an integer, got 20\.0"):
        config_from_dict({"planner": {"horizon": 20.0}})
    with pytest.raises(ConfigError, match=r"planner\.x_min\[0\] must be a number, got 'a'"):
        config_from_dict({"planner": {"x_min": ["a", -1000.0, -0.04, -0.15]}})
    with pytest.raises(ConfigError, match=r"tuners\.gd\.step_rule must be one of"):
        config_from_dict({"tuners": {"gd": {"step_rule": "newton"}}})
    with pytest.raises(ConfigError, match=r"weights\.upper\.w_d must be a number"):
        config_from_dict({"weights": {"upper": {"w_d": "big"}}})
    assert config_from_dict({"planner": {"ts": 1}}).planner.ts == 1.0


def test_held_is_the_key_and_the_old_fixed_is_still_read() -> None:
    assert config_from_dict({"held": []}).held == ()
    assert config_from_dict({"fixed": ["w_d"]}).held == ("w_d",)
    assert "held" in TuningConfig().to_dict() and "fixed" not in TuningConfig().to_dict()
    with pytest.raises(ConfigError, match="not both"):
        config_from_dict({"held": [], "fixed": []})
    with pytest.raises(ConfigError, match="held: unknown weight"):
        config_from_dict({"held": ["w_x"]})


def _same(a: TuningConfig, b: TuningConfig) -> bool:
    return a.to_dict() == b.to_dict()


def test_everything_round_trips_through_a_file_max_iter_included(tmp_path: Path) -> None:
    config = config_from_dict(
        {
            "tuner": "lm",
            "held": ["w_u", "w_d"],
            "max_iter": 7,
            "planner": {"horizon": 12, "heading_hold": "base"},
            "weights": {"upper": {"w_kappa": 50.0}},
            "tuners": {"lm": {"method": "dogbox"}, "ukf": {"r_e": [1, 2, 3, 4]}},
        }
    )
    path = tmp_path / "c.toml"
    save_config(path, config)
    loaded = load_config(path)
    assert _same(loaded, config)
    assert loaded.max_iter == 7 and loaded.held == ("w_u", "w_d")
    assert loaded.options_for("ukf").r_e == (1.0, 2.0, 3.0, 4.0)
    save_config(path, dataclasses.replace(config, max_iter=None))
    assert load_config(path).max_iter is None
    for bad in (0, 2.0, "5"):
        with pytest.raises(ConfigError, match="max_iter"):
            config_from_dict({"max_iter": bad})
