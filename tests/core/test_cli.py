# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m blender_viewsel evaluate``: output, JSON schema, reproducibility, and one-line errors (exit 2)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from blender_viewsel import cli
from blender_viewsel.core import preparation

REPO = Path(__file__).resolve().parents[2]
TOOTH = REPO / "data" / "tooth.nrrd"
FAST = ["--backend", "numpy", "--quiet"]
DATA = Path(__file__).resolve().parents[2] / "data"


def blob(n=16) -> np.ndarray:
    x, y, z = np.meshgrid(*[np.arange(n, dtype=np.float64)] * 3, indexing="ij")
    data = np.exp(-((x - 0.6 * n) ** 2 + (y - 0.4 * n) ** 2 + (z - 0.5 * n) ** 2) / (n * n / 12))
    data[2:5, 2:5, 2:5] += 1.0
    return data.astype(np.float32)


@pytest.fixture
def volume(tmp_path) -> Path:
    path = tmp_path / "blob.npy"
    np.save(path, blob())
    return path


def evaluate(capsys, *args) -> tuple[int, str, str]:
    code = cli.main(["evaluate", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *needles: str) -> str:
    assert code == cli.EXIT_BAD_INPUT == 2
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, err
    assert err.rstrip("\n").splitlines()[-1] == errors[0]  # the error is the last thing said
    for needle in needles:
        assert needle in errors[0], errors[0]
    return errors[0]


# ----------------------------------------------------------------------------- success


def test_evaluate_writes_table_and_json(capsys, volume, tmp_path):
    out_json = tmp_path / "out.json"
    code, out, err = evaluate(
        capsys, volume, "--sphere", "octahedron:1", "--partitions", "3", "--json", out_json, *FAST
    )
    assert code == 0, err
    rows = [line for line in out.splitlines() if re.match(r"^\s+\d+\s+\d+\s+\(", line)]
    assert [int(r.split()[0]) for r in rows] == [1, 2, 3]
    assert "32 views" in out and "best view:" in out
    assert "\r" not in err  # --quiet: no progress bar
    data = json.loads(out_json.read_text())
    for key in ("schema", "source", "shape", "spacing", "settings", "backend", "views", "representatives", "best",
                "timings"):  # fmt: skip
        assert key in data, key
    assert data["schema"] == "blender_viewsel.result/2"
    assert data["shape"] == [16, 16, 16]
    assert data["backend"] == "numpy"
    assert len(data["views"]) == 32
    for view in data["views"]:
        assert set(view) >= {"direction", "entropy", "likelihood", "instability", "partition"}
        assert len(view["direction"]) == 3
    assert len(data["representatives"]) == 3
    entropies = [v["entropy"] for v in data["views"]]
    assert data["best"] == int(np.argmax(entropies))
    assert isinstance(data["timings"], dict) and data["timings"]
    # The table's first rank is the best view.
    assert int(rows[0].split()[1]) == data["best"]
    assert data["settings"]["partitions"] == 3 and data["settings"]["sphere"] == "octahedron:1"


def test_no_timings_is_byte_identical(capsys, volume, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for path in (a, b):
        code, _, err = evaluate(capsys, volume, "--sphere", "octahedron:1", "--partitions", "3", "--json", path,
                                "--no-timings", *FAST)  # fmt: skip
        assert code == 0, err
    assert a.read_bytes() == b.read_bytes()
    assert json.loads(a.read_text())["timings"] is None


def test_views_picks_the_nearest_tessellation(capsys, volume, tmp_path):
    out_json = tmp_path / "v.json"
    code, out, err = evaluate(capsys, volume, "--views", "100", "--partitions", "2", "--json", out_json, *FAST)
    assert code == 0, err
    data = json.loads(out_json.read_text())
    assert len(data["views"]) == 80
    assert data["settings"]["sphere"] == "icosahedron:1"
    assert data["settings"]["views"] == 80
    assert "80 views" in out


def test_directions_on_a_circle_give_null_instability(capsys, volume, tmp_path):
    t = np.linspace(0, 2 * np.pi, 10, endpoint=False)
    directions = tmp_path / "ring.npy"
    np.save(directions, np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1))
    out_json = tmp_path / "ring.json"
    code, out, err = evaluate(capsys, volume, "--directions", directions, "--partitions", "2", "--json", out_json,
                              *FAST)  # fmt: skip
    assert code == 0, err
    data = json.loads(out_json.read_text())
    assert len(data["views"]) == 10
    assert all(v["instability"] is None for v in data["views"])
    assert '"instability": null' in out_json.read_text()


def test_nan_voxels_refused_then_accepted_with_nan_as_zero(capsys, tmp_path):
    data = blob()
    data[0, 0, :5] = np.nan
    data[1, 1, 1] = np.inf
    path = tmp_path / "holes.npy"
    np.save(path, data)
    code, _, err = evaluate(capsys, path, "--sphere", "octahedron:0", "--partitions", "2", *FAST)
    assert_one_line_error(code, err, "holes.npy", "6 voxels", "--nan-as-zero")
    code, out, err = evaluate(capsys, path, "--sphere", "octahedron:0", "--partitions", "2", "--nan-as-zero", *FAST)
    assert code == 0, err
    assert "note:" in err and "6" in err
    assert "best view:" in out


def test_importance_file(capsys, volume, tmp_path):
    importance = tmp_path / "imp.npy"
    x = np.indices((16, 16, 16))[0]
    np.save(importance, (1.0 + (x > 8)).astype(np.float32))
    plain, weighted = tmp_path / "plain.json", tmp_path / "weighted.json"
    common = ["--sphere", "octahedron:0", "--partitions", "2", "--no-timings", *FAST]
    assert evaluate(capsys, volume, "--json", plain, *common)[0] == 0
    code, _, err = evaluate(capsys, volume, "--json", weighted, "--importance", importance, *common)
    assert code == 0, err
    a, b = json.loads(plain.read_text()), json.loads(weighted.read_text())
    assert b["settings"]["importance"].endswith("imp.npy")
    assert [v["entropy"] for v in a["views"]] != [v["entropy"] for v in b["views"]]
    wrong = tmp_path / "small_imp.npy"
    np.save(wrong, np.ones((4, 4, 4), dtype=np.float32))
    code, _, err = evaluate(capsys, volume, "--importance", wrong, *common)
    assert_one_line_error(code, err, "small_imp.npy", "shape")


def test_real_volume_downsampled(capsys, tmp_path):
    out_json = tmp_path / "tooth.json"
    code, out, err = evaluate(capsys, TOOTH, "--max-resolution", "32", "--sphere", "octahedron:0", "--partitions",
                              "2", "--json", out_json, *FAST)  # fmt: skip
    assert code == 0, err
    assert "note: scored a downsampled copy" in err
    data = json.loads(out_json.read_text())
    assert data["shape"] == [103, 94, 161]
    assert max(data["scored_shape"]) == 32
    assert data["source"].endswith("tooth.nrrd")


def test_default_backend_runs_and_says_which(capsys, volume):
    code, out, err = evaluate(capsys, volume, "--sphere", "octahedron:0", "--partitions", "2", "--quiet")
    assert code == 0, err
    assert "backend:" in err
    assert "best view:" in out


def test_progress_bar_goes_to_stderr(capsys, volume):
    code, out, err = evaluate(capsys, volume, "--sphere", "octahedron:0", "--partitions", "2", "--backend", "numpy")
    assert code == 0, err
    assert "100.0%" in err and "[" in err
    assert "100.0%" not in out and "[" not in out  # the bar, not the coverage line


# ----------------------------------------------------------------------------- bad input: exit 2, one line


def test_missing_file(capsys, tmp_path):
    code, _, err = evaluate(capsys, tmp_path / "nowhere.npy", *FAST)
    assert_one_line_error(code, err, "nowhere.npy")


def test_unknown_extension(capsys, tmp_path):
    path = tmp_path / "volume.xyz"
    path.write_bytes(b"\0" * 64)
    code, _, err = evaluate(capsys, path, *FAST)
    assert_one_line_error(code, err, "volume.xyz", "unknown volume format")


@pytest.mark.parametrize("spec", ["abc", "0.5:2", "1:nan", ""])
def test_malformed_tf(capsys, volume, spec):
    code, _, err = evaluate(capsys, volume, "--tf", spec, *FAST)
    line = assert_one_line_error(code, err)
    assert "--tf" in line or "transfer function" in line


def test_malformed_tf_range(capsys, volume):
    code, _, err = evaluate(capsys, volume, "--tf-range", "5,1", *FAST)
    assert_one_line_error(code, err, "--tf-range")


def test_more_partitions_than_views(capsys, volume):
    code, _, err = evaluate(capsys, volume, "--sphere", "octahedron:0", "--partitions", "9", *FAST)
    line = assert_one_line_error(code, err, "--partitions 9", "8 views")
    assert "9" in line


def test_directions_of_the_wrong_shape(capsys, volume, tmp_path):
    directions = tmp_path / "flat.npy"
    np.save(directions, np.ones((6, 2)))
    code, _, err = evaluate(capsys, volume, "--directions", directions, *FAST)
    assert_one_line_error(code, err, "flat.npy", "shape")


def test_constant_volume(capsys, tmp_path):
    path = tmp_path / "flat.npy"
    np.save(path, np.full((8, 8, 8), 2.0, dtype=np.float32))
    code, _, err = evaluate(capsys, path, "--sphere", "octahedron:0", "--partitions", "2", *FAST)
    assert_one_line_error(code, err, "flat.npy", "constant")


def test_transfer_function_that_shows_nothing(capsys, volume):
    code, _, err = evaluate(capsys, volume, "--tf", "0:0,1:0", "--sphere", "octahedron:0", "--partitions", "2", *FAST)
    assert_one_line_error(code, err, "blob.npy", "nothing to score")


def test_raw_of_the_wrong_size(capsys, tmp_path):
    path = tmp_path / "volume.raw"
    path.write_bytes(bytes(999))
    code, _, err = evaluate(capsys, path, "--shape", "10,10,10", "--dtype", "uint8", *FAST)
    assert_one_line_error(code, err, "volume.raw", "999 bytes", "1000")


def test_raw_of_the_right_size_runs(capsys, tmp_path):
    path = tmp_path / "volume.raw"
    blob(10).tofile(path)  # C order of a symmetric-enough blob: any axis order reads a volume
    code, out, err = evaluate(capsys, path, "--shape", "10,10,10", "--dtype", "float32", "--sphere", "octahedron:0",
                              "--partitions", "2", *FAST)  # fmt: skip
    assert code == 0, err


def test_not_enough_memory_suggests_max_resolution(capsys, volume, monkeypatch):
    monkeypatch.setattr(preparation, "_available_memory", lambda: 1 << 17)
    code, _, err = evaluate(capsys, volume, "--sphere", "octahedron:0", "--partitions", "2", *FAST)
    line = assert_one_line_error(code, err, "blob.npy", "--max-resolution")
    assert re.search(r"--max-resolution \d+", line)


def test_argparse_errors_exit_2(capsys, volume):
    with pytest.raises(SystemExit) as info:
        cli.main(["evaluate", str(volume), "--sphere", "octahedron:1", "--views", "32"])
    assert info.value.code == 2
    assert "not allowed with" in capsys.readouterr().err


def test_blender_command_shares_the_parser(capsys, tmp_path):
    assert cli.blender_command(["evaluate", str(tmp_path / "gone.npy"), *FAST]) == 2
    assert "gone.npy" in capsys.readouterr().err


def test_python_m_subprocess(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, "-m", "blender_viewsel", "evaluate", str(tmp_path / "missing.npy"), "--quiet"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ") and "missing.npy" in lines[0]
    assert proc.stdout == ""


def test_importance_with_a_series_is_refused(capsys, tmp_path):
    paths = []
    for step in range(2):
        paths.append(tmp_path / f"t{step}.npy")
        np.save(paths[-1], np.random.default_rng(step).random((8, 8, 8)).astype(np.float32))
    code = cli.main(["evaluate", *map(str, paths), "--importance", str(paths[0]), *FAST])
    assert code == 2
    assert "--importance" in capsys.readouterr().err


def test_json_into_a_new_folder(capsys, volume, tmp_path):
    out = tmp_path / "new" / "folder" / "result.json"
    code, _, _ = evaluate(capsys, volume, "--sphere", "octahedron:0", "--partitions", "2", "--json", str(out), *FAST)
    assert code == 0 and json.loads(out.read_text())["schema"] == "blender_viewsel.result/2"


def test_a_missing_package_is_one_line(capsys, tmp_path, hide_module):
    path = tmp_path / "v.nrrd"
    path.write_bytes(b"NRRD0004\n")
    hide_module("nrrd")
    assert cli.main(["evaluate", str(path), *FAST]) == 2
    err = capsys.readouterr().err
    assert "pynrrd" in err and "Traceback" not in err


# ----------------------------------------------------------------------------- review findings


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--tf-range=-1e300,0"], None),  # wider than float32: must not crash
        (["--tf", "ramp:0.3"], "takes no parameter"),
        (["--atom-budget", "1"], "--atom-budget must be at least"),
        (["--views", "20480"], "would take about"),
    ],
)
def test_review_inputs_are_handled(capsys, volume, extra, needle):
    where = [] if "--views" in extra else ["--sphere", "octahedron:0"]
    code, out, err = evaluate(capsys, volume, *where, "--partitions", "2", *FAST, *extra)
    assert "Traceback" not in err
    if needle is None:
        assert code == 0 and "best view" in out
    else:
        assert_one_line_error(code, err, needle)


@pytest.mark.parametrize("content", [b"", "npz"])
def test_unreadable_directions_files(capsys, volume, tmp_path, content):
    path = tmp_path / "d.npy"
    if content == "npz":
        path = tmp_path / "d.npz"
        np.savez(path, a=np.eye(3))
    else:
        path.write_bytes(content)
    code, _, err = evaluate(capsys, volume, "--directions", path, *FAST)
    assert_one_line_error(code, err, path.name)


def test_few_directions_get_one_region_each_by_default(capsys, volume, tmp_path):
    path = tmp_path / "three.npy"
    np.save(path, np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]))
    out = tmp_path / "r.json"
    code, _, _ = evaluate(capsys, volume, "--directions", path, "--json", out, *FAST)
    assert code == 0 and len(json.loads(out.read_text())["representatives"]) == 3


def test_all_zero_importance_names_the_importance_file(capsys, volume, tmp_path):
    zeros = tmp_path / "zeros.npy"
    np.save(zeros, np.zeros(blob().shape, dtype=np.float32))
    code, _, err = evaluate(capsys, volume, "--importance", zeros, "--sphere", "octahedron:0", *FAST)
    assert_one_line_error(code, err, "zeros.npy", "importance is 0")


def test_step_of_a_netcdf_series(capsys, tmp_path):
    out = tmp_path / "r.json"
    code, _, err = evaluate(capsys, DATA / "contour.cdf", "--grid", "T", "--step", "2", "--sphere", "octahedron:0",
                            "--partitions", "2", "--json", out, *FAST)  # fmt: skip
    assert code == 0, err
    assert json.loads(out.read_text())["shape"] == [36, 33, 10]
    code, _, err = evaluate(capsys, DATA / "contour.cdf", "--grid", "T", "--step", "7", *FAST)
    assert_one_line_error(code, err, "contour.cdf", "out of range")


# ----------------------------------------------------------------------------- options from their description


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--max-turn", "0"], "--max-turn must be in (0, 180] degrees per step, got 0.0"),
        (["--k", "1"], "--k must be in (0, 1), got 1.0"),
        (["--likelihood-threshold", "nan"], "--likelihood-threshold must be >= 0 bits, got nan"),
        (["--partitions", "0"], "--partitions must be at least 1, got 0"),
    ],
)
def test_option_errors_name_the_flag(capsys, tmp_path, extra, needle):
    steps = []
    for step in range(2):  # a series: its options are checked too
        steps.append(tmp_path / f"t{step}.npy")
        np.save(steps[-1], blob(8) * (1 + step))
    code, _, err = evaluate(capsys, *steps, "--sphere", "octahedron:0", *extra, *FAST)
    assert_one_line_error(code, err, needle)


def test_engine_takes_blenders_own_eevee_name_too():
    parser = cli.build_parser()
    for name in ("EEVEE", "BLENDER_EEVEE_NEXT", "BLENDER_EEVEE"):
        assert parser.parse_args(["evaluate", "v.npy", "--engine", name]).engine == "EEVEE"
    with pytest.raises(SystemExit):
        parser.parse_args(["evaluate", "v.npy", "--engine", "WORKBENCH"])
