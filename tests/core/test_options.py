# SPDX-License-Identifier: GPL-3.0-or-later
"""Options described once (core.options, core.settings): the command line is generated from the description,
values are checked against it, and an error names its option as each front end shows it."""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import pytest

from blender_viewsel import cli
from blender_viewsel.core.backend import BACKENDS
from blender_viewsel.core.options import Option, OptionError
from blender_viewsel.core.partition import REPRESENTATIVES
from blender_viewsel.core.settings import (
    LookOptions,
    PresetOptions,
    ReadingOptions,
    SeriesOptions,
    Settings,
    StillsOptions,
    TourOptions,
    ViewOptions,
)
from blender_viewsel.core.transfer_function import PRESETS

OPTION_CLASSES = (
    Settings,
    SeriesOptions,
    ViewOptions,
    ReadingOptions,
    StillsOptions,
    PresetOptions,
    TourOptions,
    LookOptions,
)


def _actions() -> dict[str, argparse.Action]:
    evaluate = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices[
        "evaluate"
    ]
    return {flag: action for action in evaluate._actions for flag in action.option_strings}


def _parse(*argv: str) -> argparse.Namespace:
    return cli.build_parser().parse_args(["evaluate", "v.npy", *argv])


def test_every_command_line_option_is_an_argument_with_its_described_default_and_choices():
    actions = _actions()
    described = [o for cls in OPTION_CLASSES for o in cls.described() if o.cli]
    assert len({o.name for o in described}) == len(described)  # one name, one flag
    for option in described:
        action = actions[option.flag]
        assert action.dest == option.name
        assert action.default == option.default, option.name
        if option.choices and not option.open_choices:
            assert tuple(action.choices) == option.values
    assert not any(o.cli for o in PresetOptions.described())
    assert "--preset" not in actions


def test_choices_come_from_the_core_lists():
    assert Settings.described_option("representative").values == REPRESENTATIVES
    assert ViewOptions.described_option("backend").values == BACKENDS
    presets = PresetOptions.described_option("preset").values
    assert set(presets) <= set(PRESETS) and "linear" not in presets  # an alias of ramp, listed once
    # The panel's enums keep their order: Blender stores an enum's position in saved files.
    assert presets == ("ramp", "tent", "step", "high", "opaque")
    spheres = ViewOptions.described_option("sphere").choices
    assert [c.value for c in spheres] == ["octahedron:1", "icosahedron:1", "octahedron:2", "icosahedron:2",
                                          "octahedron:3", "icosahedron:3"]  # fmt: skip
    assert [c.label for c in spheres] == ["32 views", "80 views", "128 views", "320 views", "512 views", "1280 views"]


def test_parsed_arguments_become_the_options():
    args = _parse("--partitions", "3", "--k", "0.5", "--segments", "2", "--nan-as-zero", "--grid", "T")
    assert Settings.from_options(args) == Settings(partitions=3)
    assert SeriesOptions.from_options(args) == SeriesOptions(k=0.5, segments=2)
    assert ReadingOptions.from_options(args) == ReadingOptions(grid="T", nan_as_zero=True)
    assert Settings.from_options(_parse()) == Settings()  # the CLI's defaults are the core's


def test_unified_stills_defaults_and_engine_aliases():
    stills = StillsOptions.from_options(_parse())
    assert (stills.size(), stills.sample_count(), stills.engine) == ((1280, 720), 32, "CYCLES")  # CPU-suited
    full = StillsOptions.from_options(_parse("--quality", "full"))
    assert (full.size(), full.sample_count()) == ((1920, 1080), 64)  # presentation size, one option away
    assert _parse("--engine", "BLENDER_EEVEE_NEXT").engine == "EEVEE"  # the 4.x identifier still works
    assert _parse("--engine", "EEVEE").engine == "EEVEE"


def test_automatic_spelled_as_a_value_reads_as_none():
    """A Blender property cannot be None: 0 or "" stands for automatic there, and only there."""
    panel = SimpleNamespace(partitions=0, likelihood_threshold=0.0, max_resolution=0, bins=64, backend="numpy")
    assert Settings.from_options(panel, properties=True) == Settings(bins=64)
    assert Settings.from_options(SimpleNamespace(partitions=0)).partitions == 0  # the CLI's 0 is a 0 ...
    with pytest.raises(OptionError, match="--partitions must be at least 1, got 0"):
        Settings.from_options(SimpleNamespace(partitions=0)).check(32)  # ... and refused
    assert ReadingOptions.from_options(SimpleNamespace(grid="", shape="", dtype=""), properties=True) == (
        ReadingOptions()
    )


def test_an_error_names_its_option_as_each_front_end_shows_it():
    with pytest.raises(OptionError) as caught:
        Settings(partitions=9).check(8)
    error = caught.value
    assert error.option.name == "partitions"
    assert str(error) == "--partitions 9 is more than the 8 views"  # the command line
    assert str(error.named(lambda o: o.label)) == "Regions 9 is more than the 8 views"  # the panel
    assert str(error.named(lambda o: o.name)) == "partitions 9 is more than the 8 views"  # Python


@pytest.mark.parametrize(
    "options,message",
    [
        (Settings(bins=1), "--bins must be at least 2, got 1"),
        (Settings(opacity_threshold=float("nan")), "--opacity-threshold must be in [0, 1], got nan"),
        (Settings(likelihood_threshold=-1.0), "--likelihood-threshold must be >= 0 bits, got -1.0"),
        (Settings(separation=float("inf")), "--separation must be >= 0 bits, got inf"),
        (Settings(angular_weight=2.0), "--angular-weight must be in [0, 1], got 2.0"),
        (Settings(atom_budget=10), "--atom-budget must be at least 64, got 10"),
        (Settings(max_resolution=1), "--max-resolution must be at least 2, got 1"),
        (
            Settings(representative="best"),
            "--representative must be one of coverage, entropy, likely, unlikely, got 'best'",
        ),
        (Settings(importance_mode="add"), "--importance-mode must be one of multiply, replace, got 'add'"),
        (SeriesOptions(k=1.0), "--k must be in (0, 1), got 1.0"),
        (SeriesOptions(segments=0), "--segments must be at least 1, got 0"),
        (SeriesOptions(segments=5), "--segments 5 is more than the 4 steps"),
        (SeriesOptions(path_penalty=-0.1), "--path-penalty must be >= 0 bits per radian, got -0.1"),
        (SeriesOptions(max_turn=0.0), "--max-turn must be in (0, 180] degrees per step, got 0.0"),
        (SeriesOptions(max_turn="far"), "--max-turn must be a number, got 'far'"),
    ],
)
def test_values_out_of_their_described_range_are_refused(options, message):
    with pytest.raises(OptionError) as caught:
        options.check(4) if isinstance(options, SeriesOptions) else options.check(32)
    assert str(caught.value) == message


def test_stills_and_panel_only_options_are_checked_too():
    with pytest.raises(OptionError, match=r"^--resolution must be in \[8, 65536\], got 4$"):
        StillsOptions(resolution=4).check_values()
    with pytest.raises(OptionError, match="^--engine must be one of CYCLES, EEVEE"):
        StillsOptions(engine="WORKBENCH").check_values()
    with pytest.raises(OptionError) as caught:
        PresetOptions(preset_parameter=1.5).check_values()
    assert str(caught.value) == "Parameter must be in [0, 1], got 1.5"  # no flag: named by its label
    ViewOptions(sphere="icosahedron:4").check_values()  # the panel lists some spheres; any is allowed


def test_a_new_option_reaches_the_command_line_from_its_description_alone():
    option = Option("look", str, "plain", "Look", "how it looks", choices=Settings.described_option("bins").choices)
    parser = argparse.ArgumentParser()
    cli.add_options(parser, option)
    assert parser.parse_args([]).look == "plain" and parser.parse_args(["--look", "x"]).look == "x"
    assert "how it looks (default: plain)" in parser.format_help()
