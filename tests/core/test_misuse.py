# SPDX-License-Identifier: GPL-3.0-or-later
"""Inputs the audit of issue 24 found mishandled: a 4D file scored as its first step, NaN importance, a
malformed ``--against`` result, a negative ``--tf-range``; each an answer or one line, never a traceback."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blender_viewsel import api, cli
from blender_viewsel.core.errors import ViewselError

FAST = ["--backend", "numpy", "--quiet", "--sphere", "octahedron:0", "--partitions", "2", "--no-timings"]


def blob(n: int = 10, seed: int = 0) -> np.ndarray:
    g = np.indices((n, n, n)).astype(np.float32) - (n - 1) / 2 - seed
    return np.exp(-(g**2).sum(axis=0) / 10).astype(np.float32)


def main(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def four_d(tmp_path):
    path = tmp_path / "steps.npy"
    np.save(path, np.stack([blob(seed=s) for s in range(3)], axis=-1))  # a[x, y, z, t]
    return path


def test_a_4d_file_is_not_scored_as_its_first_step(capsys, tmp_path, four_d):
    code, _, err = main(capsys, "score", four_d, "--direction", "1,0,0", "--backend", "numpy")
    assert code == 2 and err.strip() == f"error: {four_d}: the file holds 3 time steps; pick one with --step"
    np.save(tmp_path / "v.npy", blob())
    code, _, err = main(capsys, "evaluate", tmp_path / "v.npy", "--importance", four_d, *FAST)
    assert code == 2 and "the importance file holds 3 time steps" in err
    with pytest.raises(ViewselError, match="holds 3 time steps; pick one with"):
        api.evaluate(four_d, views=8, backend="numpy")
    assert len(api.evaluate(four_d, views=8, backend="numpy", reading=api.ReadingOptions(step=1)).views) == 8


def test_a_4d_file_in_a_batch_is_an_error_row_not_its_first_step(capsys, tmp_path, four_d):
    np.save(tmp_path / "v.npy", blob())
    code, _, _ = main(capsys, "evaluate-batch", tmp_path, "--out", tmp_path / "out", *FAST)
    assert code == 2
    rows = (tmp_path / "out" / "summary.tsv").read_text().splitlines()[1:]
    assert [row.split("\t")[:2] for row in rows] == [["steps.npy", "error"], ["v.npy", "ok"]]
    assert "holds 3 time steps" in rows[0]


def test_a_nan_importance_voxel_weighs_nothing(tmp_path):
    from blender_viewsel.core.formats import read_importance, read_volume

    np.save(tmp_path / "v.npy", blob())
    weights = np.full((10, 10, 10), 5.0, dtype=np.float32)
    weights[0, 0, 0] = np.nan
    np.save(tmp_path / "w.npy", weights)
    read = read_importance(tmp_path / "w.npy", read_volume(tmp_path / "v.npy"), nan_as_zero=True)
    assert read.data[0, 0, 0] == 0.0 and read.data[1, 1, 1] == 5.0


@pytest.mark.parametrize(
    ("content", "why"),
    [
        ("[1, 2]", "a JSON list, not an object"),
        ("[" * 100000 + "]" * 100000, "nested too deeply"),
        ("entropy", "entropy is 'x', not a float"),
    ],
)
def test_a_malformed_against_file_is_one_line(capsys, tmp_path, content, why):
    np.save(tmp_path / "v.npy", blob())
    good = tmp_path / "r.json"
    assert main(capsys, "evaluate", tmp_path / "v.npy", *FAST, "--json", good)[0] == 0
    if content == "entropy":
        data = json.loads(good.read_text())
        data["views"][0]["entropy"] = "x"
        content = json.dumps(data)
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    code, _, err = main(capsys, "score", tmp_path / "v.npy", "--direction", "1,0,0", "--against", bad,
                        "--backend", "numpy")  # fmt: skip
    assert code == 2
    assert err.strip().splitlines()[-1] == f"error: {bad}: not a readable result file ({why})"


@pytest.mark.parametrize("direction", ["0,0,0", "nan,1,0"])
def test_score_refuses_a_direction_that_is_none(capsys, tmp_path, direction):
    np.save(tmp_path / "v.npy", blob())
    code, _, err = main(capsys, "score", tmp_path / "v.npy", "--direction", direction, "--backend", "numpy")
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: ")


def test_a_negative_tf_range_is_taken(capsys, tmp_path):
    np.save(tmp_path / "ct.npy", blob() * 4000 - 1000)  # Hounsfield-like values
    code, _, err = main(capsys, "evaluate", tmp_path / "ct.npy", *FAST, "--tf-range", "-1000,3000",
                        "--json", tmp_path / "r.json")  # fmt: skip
    assert code == 0, err
    assert json.loads((tmp_path / "r.json").read_text())["settings"]["tf_range"] == [-1000.0, 3000.0]


def test_two_files_numbering_one_frame_are_named_not_dropped(capsys, tmp_path):
    for name in ("s_1.npy", "s_01.npy", "s_2.npy"):
        np.save(tmp_path / name, blob())
    code, _, err = main(capsys, "evaluate", tmp_path / "s_2.npy", *FAST)
    assert code == 2
    assert "s_01.npy and s_1.npy both number frame 1: rename or move one" in err or (
        "s_1.npy and s_01.npy both number frame 1: rename or move one" in err
    )


def test_a_one_step_4d_file_says_how_to_score_it(capsys, tmp_path):
    path = tmp_path / "one.npy"
    np.save(path, blob()[..., None])
    code, _, err = main(capsys, "evaluate", path, *FAST)
    assert code == 2
    assert err.strip() == (
        f"error: {path}: a time series needs at least 2 steps, got 1: score its one volume with --step 0 "
        "(reading.step), or --no-series"
    )
    assert main(capsys, "evaluate", path, "--step", "0", *FAST)[0] == 0


def test_a_numpy_number_in_a_message_reads_as_a_number():
    with pytest.raises(ViewselError) as caught:
        api.evaluate(blob(), settings=api.Settings(representative=np.float64(11.5)), views=8, backend="numpy")
    assert str(caught.value).endswith("not 11.5")


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--resolution", "100000", "--resolution must be in [8, 65536], got 100000"),
    ("--aspect", "1:100000",
     "--aspect 1:100000 makes stills 1280x128000000: Blender renders at most 65536 pixels a side"),
])  # fmt: skip
def test_stills_blender_would_clamp_are_refused_before_the_work(capsys, tmp_path, option, value, message):
    np.save(tmp_path / "v.npy", blob())
    code, _, err = main(capsys, "evaluate", tmp_path / "v.npy", *FAST, "--render", tmp_path / "stills", option, value)
    assert code == 2 and err.strip() == f"error: {message}"
    assert not (tmp_path / "stills").exists()


def test_the_pixel_bound_applies_to_the_qualitys_own_width():
    with pytest.raises(ViewselError, match="makes stills 1920x192000000: Blender renders at most 65536"):
        api.StillsOptions(quality="full", aspect="1:100000").check_values()
    assert api.StillsOptions(quality="full", aspect="1:34").size() == (1920, 65280)


def _nrrd_header(*lines: str) -> bytes:
    fields = ["NRRD0004", "type: float", "dimension: 3", "sizes: 4 4 4", "encoding: raw", "endian: little", *lines]
    return ("\n".join(fields) + "\n\n").encode("utf-8")


def test_nrrd_space_directions_none_is_told_as_such(tmp_path):
    from blender_viewsel.core.formats import read_volume

    path = tmp_path / "v.nrrd"
    path.write_bytes(_nrrd_header("space dimension: 3", "space directions: none (1,0,0) (0,1,0)") + bytes(256))
    with pytest.raises(ViewselError, match=r"axis 0 has no space direction \('none' in 'space directions'\)"):
        read_volume(path)


def test_an_nhdr_data_file_named_in_utf8_is_found(tmp_path):
    from blender_viewsel.core.formats import read_volume

    (tmp_path / "données.raw").write_bytes(np.arange(64, dtype="<f4").tobytes())
    (tmp_path / "v.nhdr").write_bytes(_nrrd_header("data file: données.raw"))
    volume = read_volume(tmp_path / "v.nhdr")
    assert volume.shape == (4, 4, 4) and volume.data[3, 0, 0] == 3.0


@pytest.mark.parametrize(("suffix", "dtype"), [(".nrrd", "uint8"), (".nrrd", "float32"), (".nrrd", "int16"),
                                               (".nii.gz", "uint8"), (".nii.gz", "float32")])  # fmt: skip
@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_the_memory_check_counts_every_copy_a_read_makes(tmp_path, suffix, dtype, encoding):
    import tracemalloc

    import nibabel
    import nrrd

    from blender_viewsel.core.formats import read_volume
    from blender_viewsel.core.formats.common import dense_read_bytes

    n = 96
    data = (blob(n) * 100).astype(dtype)  # smooth: its gzip stream is small, as a bomb's is
    path = tmp_path / f"v{suffix}"
    if suffix == ".nrrd":
        nrrd.write(str(path), data, {"encoding": encoding})
    elif encoding == "raw":
        pytest.skip("a .nii.gz is gzip")
    else:
        nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), str(path))
    tracemalloc.start()
    try:
        read_volume(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak <= dense_read_bytes(n**3, np.dtype(dtype).itemsize)


def test_the_new_api_parameters_are_checked_by_type():
    from blender_viewsel.arguments import check_arguments

    check_arguments("build_scene", {"tf": None})  # None: the transfer function the result was scored with
    check_arguments("evaluate_series", {"sources": api.Sources(("a.npy", "b.npy"))})
    with pytest.raises(ViewselError, match=r"evaluate\(\): tf must be a transfer function spec"):
        check_arguments("evaluate", {"tf": None})
    with pytest.raises(ViewselError, match=r"read_volume\(\): max_resolution must be None or a whole number"):
        api.read_volume("v.npy", max_resolution="256")
    with pytest.raises(ViewselError, match=r"reading.channel must be a whole number, not 1.5"):
        api.read_volume("v.npy", api.ReadingOptions(channel=1.5))
