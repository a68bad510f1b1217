# SPDX-License-Identifier: GPL-3.0-or-later
"""The panel's properties are generated from the options' description; its errors name options by their labels."""

from __future__ import annotations

import pytest

bpy = pytest.importorskip("bpy")

from blender_viewsel.core.settings import (  # noqa: E402
    LookOptions,
    ReadingOptions,
    SeriesOptions,
    Settings,
    StillsOptions,
    TourOptions,
    ViewOptions,
)


def _rna(owner, name):
    return owner.bl_rna.properties[name]


@pytest.mark.parametrize("cls", [Settings, ViewOptions, StillsOptions, TourOptions, LookOptions])
def test_scene_properties_are_the_described_options(cls):
    props = bpy.context.scene.viewsel
    for option in cls.described():
        if not option.panel:
            assert option.name not in props.bl_rna.properties
            continue
        rna = _rna(props, option.name)
        assert rna.name == option.label
        stored = option.automatic if option.default is None else option.default
        assert getattr(props, option.name) == (pytest.approx(stored) if option.kind is float else stored)
        if option.choices:
            assert [item.identifier for item in rna.enum_items] == list(option.values)
            assert [item.name for item in rna.enum_items] == [c.label for c in option.choices]
        if option.default is None:
            assert option.automatic_means in rna.description  # says what the automatic value stands for
        if option.minimum is not None:
            assert rna.hard_min <= option.minimum


def test_the_panel_and_the_command_line_share_their_defaults():
    from blender_viewsel import cli

    args = cli.build_parser().parse_args(["evaluate", "v.npy"])
    props = bpy.context.scene.viewsel
    assert Settings.from_options(props, properties=True) == Settings.from_options(args) == Settings()
    assert StillsOptions.from_options(props, properties=True) == StillsOptions.from_options(args) == StillsOptions()
    assert (props.quality, props.resolution, props.samples, props.engine) == ("standard", 0, 0, "CYCLES")  # 0: auto
    assert StillsOptions.from_options(props, properties=True).size() == (1280, 720)
    props.opacity_threshold, props.likelihood_threshold = 0.3, 0.07  # kept in single precision, read as typed
    assert Settings.from_options(props, properties=True) == Settings(opacity_threshold=0.3, likelihood_threshold=0.07)
    assert SeriesOptions.from_options(bpy.context.scene.viewsel_series, properties=True) == SeriesOptions()


def test_series_and_import_properties_are_generated_too():
    series = bpy.context.scene.viewsel_series
    for option in SeriesOptions.described():
        assert _rna(series, option.name).name == option.label
    assert _rna(series, "grid").description.startswith("VDB grid or NetCDF variable")
    importer = bpy.ops.viewsel.import_volume.get_rna_type().properties
    for option in ReadingOptions.described():
        assert (option.name in importer) == option.panel
        if option.panel:
            assert importer[option.name].name == option.label


def test_panel_errors_name_the_option_by_its_label(ball_npy, fast_settings):
    bpy.ops.viewsel.import_volume(filepath=str(ball_npy))
    fast_settings.partitions = 40
    with pytest.raises(RuntimeError, match="Regions 40 is more than the 32 views") as caught:
        bpy.ops.viewsel.evaluate_views()
    assert "--partitions" not in str(caught.value)
    fast_settings.partitions = 0  # automatic: 5 regions
    assert "FINISHED" in bpy.ops.viewsel.evaluate_views()
    assert len(bpy.context.scene.viewsel.result_json) and len({v.region for v in bpy.context.scene.viewsel.views}) == 5


def test_series_option_errors_are_named_as_shown(tmp_path, fast_settings):
    import numpy as np

    folder = tmp_path / "series"
    folder.mkdir()
    for i in range(2):
        np.save(folder / f"t{i}.npy", np.random.default_rng(i).random((8, 8, 8)).astype(np.float32))
    props = bpy.context.scene.viewsel_series
    props.source, props.segments = str(folder), 3
    objects = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="Segments 3 is more than the 2 steps"):
        bpy.ops.viewsel.evaluate_series()
    assert len(bpy.data.objects) == objects  # the series brought in for the run went again


def test_series_panel_reads_a_stored_result_once(monkeypatch):
    import json

    import numpy as np

    from blender_viewsel.core import timevarying
    from blender_viewsel.core.pipeline import run
    from blender_viewsel.core.transfer_function import parse_transfer_function
    from blender_viewsel.core.view_sphere import parse_sphere
    from blender_viewsel.core.volume import VolumeData
    from blender_viewsel.gpu import NumpyBackend
    from blender_viewsel.scene import series
    from blender_viewsel.ui.series_panel import VIEWSEL_PT_series

    rng = np.random.default_rng(0)
    steps = [VolumeData(data=rng.random((8, 8, 8)).astype(np.float32), name=f"t{i}", step=i) for i in range(2)]
    tf, sphere = parse_transfer_function("ramp"), parse_sphere("octahedron:0")
    result = run(
        timevarying.evaluate_series(steps, tf, sphere, NumpyBackend(), Settings(partitions=2), SeriesOptions())
    )
    scene = bpy.context.scene
    assert series.shown_series_result(scene) is None
    reads = []
    monkeypatch.setattr(series.json, "loads", lambda text: reads.append(1) or json.JSONDecoder().decode(text))
    scene.viewsel_series.result_json = result.to_json()
    labels = []

    class Layout:
        def __getattr__(self, name):
            return lambda *args, **kwargs: labels.append(kwargs.get("text")) or self

    for _ in range(3):  # three redraws
        VIEWSEL_PT_series.draw(type("Panel", (), {"layout": Layout()})(), bpy.context)
    assert len(reads) == 1
    assert f"Best fixed view {result.series.best_fixed.view}: " in " ".join(filter(None, labels))
    shown = series.shown_series_result(scene)
    assert shown is series.shown_series_result(scene) and [p.view for p in shown.series.path] == [
        p.view for p in result.series.path
    ]
    assert series.stored_series_result(scene) is not shown  # the operators get a copy of their own
    scene.viewsel_series.result_json = result.to_json().replace('"best"', '"best" ', 1)
    assert series.shown_series_result(scene) is not shown  # a new result is read anew
