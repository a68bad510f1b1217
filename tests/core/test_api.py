# SPDX-License-Identifier: GPL-3.0-or-later
"""The public API's scoring half (``blender_viewsel.api``): plain values in and out, one error type, no bpy."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from blender_viewsel import api, cli
from blender_viewsel.core.volume import VolumeData
from blender_viewsel.gpu.numpy_backend import NumpyBackend

ROOT = Path(__file__).resolve().parents[2]
FAST = dict(views="octahedron:1", settings=api.Settings(partitions=3), backend="numpy")


def lopsided(n: int = 16, shift: float = 0.0) -> np.ndarray:
    """A soft ball with a lump off to one side (moved along x by ``shift`` voxels): views differ."""
    g = np.indices((n, n, n)).astype(np.float32) - (n - 1) / 2
    ball = np.exp(-(g**2).sum(axis=0) / (n * n / 16))
    lump = np.exp(-(((g - np.array([0.3 * n + shift, 0, 0.1 * n])[:, None, None, None]) ** 2).sum(axis=0)) / 4)
    return (ball + 1.5 * lump).astype(np.float32)


@pytest.fixture
def volume_file(tmp_path) -> Path:
    path = tmp_path / "lump.npy"
    np.save(path, lopsided())
    return path


def test_every_public_name_is_there_and_documented():
    for name in api.__all__:
        item = getattr(api, name)
        assert (item.__doc__ or "").strip(), f"api.{name} has no docstring"


def test_the_scoring_half_needs_no_bpy(volume_file):
    code = (
        "import sys; sys.modules['bpy'] = None\n"  # importing bpy now fails
        "from blender_viewsel import api\n"
        f"r = api.evaluate({str(volume_file)!r}, views=8, backend='numpy')\n"
        "print(len(r.views), r.best)"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    views, best = map(int, done.stdout.split())
    assert views == api.view_sphere(8).count and 0 <= best < views


def test_a_file_an_array_and_a_volume_give_one_result(volume_file):
    from_file = api.evaluate(volume_file, "tent:0.5", **FAST)
    from_array = api.evaluate(np.load(volume_file), "tent:0.5", **FAST)
    volume = VolumeData(data=np.load(volume_file), spacing=(1.0, 1.0, 1.0), name="v", source="v")
    from_volume = api.evaluate(volume, "tent:0.5", **FAST)
    assert len(from_file.views) == api.view_sphere("octahedron:1").count and len(from_file.representatives) == 3
    for other in (from_array, from_volume):
        assert other.representatives == from_file.representatives
        assert [v.entropy for v in other.views] == pytest.approx([v.entropy for v in from_file.views], abs=1e-9)
    assert from_file.source == str(volume_file)


def test_views_settings_and_progress_are_taken_as_given(volume_file):
    told, said = [], []
    result = api.evaluate(
        volume_file, views=30, settings=api.Settings(partitions=2, bins=64), backend="numpy",
        progress=lambda fraction, message: told.append(fraction), log=said.append,
    )  # fmt: skip
    assert len(result.views) == 32  # the tessellation nearest 30 views
    assert len(result.representatives) == 2 and result.settings["bins"] == 64
    assert told and all(0.0 <= f <= 1.0 for f in told) and told == sorted(told)
    assert said == [f"backend: numpy ({NumpyBackend().renderer}): asked for"]


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda path: api.evaluate(path.with_name("missing.npy"), backend="numpy"), "missing.npy: no such file"),
        (lambda path: api.evaluate(path, "ramp,,", backend="numpy"), "'ramp,,'"),
        (lambda path: api.evaluate(path, views="dodecagon:2", backend="numpy"), "dodecagon"),
        (lambda path: api.evaluate(path, settings=api.Settings(partitions=500), **{"views": 8}), "more than the"),
        (lambda path: api.evaluate(np.load(path), cluster="local:1"), "give files"),
        (lambda path: api.evaluate_series([path], backend="numpy"), "not a time series"),
    ],
)
def test_bad_input_raises_the_one_documented_error(volume_file, call, message):
    with pytest.raises(api.ViewselError, match=message):
        call(volume_file)


def test_a_series_from_volumes_keys_a_path():
    steps = [
        VolumeData(data=lopsided(shift=s), spacing=(1.0, 1.0, 1.0), name=f"t{i}", source=f"t{i}")
        for i, s in enumerate((-3.0, 0.0, 3.0))
    ]
    result = api.evaluate_series(steps, views=8, backend="numpy", series=api.SeriesOptions(k=0.5))
    assert [s.step for s in result.series.steps] == [0, 1, 2]
    assert len(result.series.path) == 3 and result.settings["k"] == 0.5


def test_score_a_direction_and_a_camera_against_a_result(volume_file, tmp_path):
    result = api.evaluate(volume_file, **FAST)
    best = result.views[result.best]
    score, comparison = api.score(volume_file, best.direction, against=result, settings=FAST["settings"],
                                  backend="numpy")  # fmt: skip
    assert score.entropy == pytest.approx(best.entropy, abs=1e-5)
    assert comparison.rank == 1 and comparison.nearest == result.best
    aimed = api.Aim(tuple(20.0 * np.asarray(best.direction) + 7.5))  # looking at the centre
    camera_score, placed = api.score(volume_file, aimed, against=result, backend="numpy")
    assert camera_score.distance is not None and placed.ranked == pytest.approx(best.entropy, abs=1e-5)
    saved = tmp_path / "result.json"
    result.write(saved)
    with pytest.raises(api.ViewselError, match=r"result\.json: evaluated with other settings: bins"):
        api.score(volume_file, best.direction, against=saved, settings=api.Settings(bins=16), backend="numpy")


def test_a_batch_writes_a_result_per_volume_and_tells_the_failures(tmp_path):
    folder = tmp_path / "volumes"
    folder.mkdir()
    np.save(folder / "a.npy", lopsided())
    np.save(folder / "b.npy", lopsided(shift=2.0))
    (folder / "c.nrrd").write_text("not a nrrd")
    entries = api.evaluate_batch(folder, tmp_path / "out", views=8, backend="numpy")
    by_name = {Path(e.source).name: e for e in entries}
    assert sorted(by_name) == ["a.npy", "b.npy", "c.nrrd"]
    assert by_name["c.nrrd"].result is None and "NRRD" in by_name["c.nrrd"].error
    for name in ("a.npy", "b.npy"):
        stored = json.loads(Path(by_name[name].json).read_text())
        assert stored["representatives"] == by_name[name].result.representatives
    assert (tmp_path / "out" / "summary.tsv").is_file()


def test_the_command_line_goes_through_the_api(volume_file, monkeypatch, capsys):
    """One path per job: ``evaluate`` and ``score`` call the API's functions, not copies of them."""
    calls = []
    for name in ("evaluate", "score"):
        real = getattr(api, name)
        monkeypatch.setattr(api, name, lambda *a, _real=real, _name=name, **k: calls.append(_name) or _real(*a, **k))
    argv = ["--backend", "numpy", "--quiet", "--sphere", "octahedron:0", "--partitions", "2"]
    assert cli.main(["evaluate", str(volume_file), *argv]) == 0
    assert cli.main(["score", str(volume_file), "--direction", "1,0,0", "--backend", "numpy"]) == 0
    assert calls == ["evaluate", "score"]
    assert "entropy:" in capsys.readouterr().out


def test_the_progress_bar_tells_the_time_left_once_it_can():
    assert cli.time_left(0.01, 30.0) == "" and cli.time_left(0.5, 1.0) == ""  # too early to tell
    assert cli.time_left(0.25, 10.0) == "~30s left"
    assert cli.time_left(0.1, 40.0) == "~6m00s left"
    assert cli.time_left(1.0, 40.0) == ""


def _numbered_series(folder: Path, count: int = 3) -> list[Path]:
    paths = []
    for step in range(count):
        paths.append(folder / f"scan{step + 1}.npy")
        np.save(paths[-1], lopsided(shift=step))
    return paths


def test_the_command_line_finds_a_series_once_through_the_api(tmp_path, monkeypatch, capsys):
    """Series detection, the steps' listing and the sequence note are the API's (``find_sources``): the command
    line lists the steps once, and its starting points come from the API too."""
    from blender_viewsel.core import series

    paths = _numbered_series(tmp_path)
    listed = []
    real = series.series_files
    monkeypatch.setattr(series, "series_files", lambda *a, **k: listed.append(a) or real(*a, **k))
    out = tmp_path / "series.json"
    argv = ["evaluate", str(paths[0]), "--backend", "numpy", "--quiet", "--sphere", "octahedron:1", "--partitions",
            "2", "--starting-points", "2", "--json", str(out)]  # fmt: skip
    assert cli.main(argv) == 0
    assert len(listed) == 1
    err = capsys.readouterr().err
    assert sum("numbered siblings" in line for line in err.splitlines()) == 1  # said once, as the run began
    stored = json.loads(out.read_text())
    assert "numbered siblings" in stored["notes"][0] and len(stored["starting_points"]) == 2


def test_find_sources_says_what_the_files_are(tmp_path, volume_file):
    paths = _numbered_series(tmp_path)
    one = api.find_sources(volume_file)
    assert not one.series and one.files == [str(volume_file)] and one.note is None
    found = api.find_sources(paths[1])
    assert found.series and found.files == [str(p) for p in paths] and "scan1.npy..scan3.npy" in found.note
    assert not api.find_sources(paths[1], series=False).series
    assert not api.find_sources(paths[1], api.ReadingOptions(step=0)).series
    with pytest.raises(api.ViewselError, match="--no-series scores one file"):
        api.find_sources(paths, series=False)
    result = api.evaluate_series(found, **FAST, explore=api.ExploreOptions(starting_points=1))
    assert result.notes[0] == found.note and len(result.starting_points) == 1


@pytest.mark.parametrize("explore, flag", [(dict(projection="perspective"), "--projection perspective"),
                                           (dict(refine=True), "--refine")])  # fmt: skip
def test_perspective_and_refinement_need_one_local_volume(volume_file, explore, flag):
    steps = [VolumeData(lopsided(shift=s), source=f"s{s}.npy") for s in range(2)]
    with pytest.raises(api.ViewselError, match=f"^{flag} scores one volume on this machine; .* for a time series"):
        api.evaluate_series(steps, **FAST, explore=api.ExploreOptions(**explore))
    with pytest.raises(api.ViewselError, match=f"^{flag} scores one volume on this machine; .* on a cluster"):
        api.evaluate(volume_file, **FAST, explore=api.ExploreOptions(**explore), cluster="local:1")
