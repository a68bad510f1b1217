# SPDX-License-Identifier: GPL-3.0-or-later
"""The command line under bad inputs and faults (issue 10): one line and exit 2, never a traceback, a hang,
a silently wrong result or a lost file.

The faults of the process itself (a closed or full stdout, a closed stderr, a file size limit) are tried
on a real ``python -m blender_viewsel`` subprocess.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from blender_viewsel import cli
from blender_viewsel.core import noteworthiness
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.transfer_function import value_index
from blender_viewsel.core.view_sphere import from_directions

REPO = Path(__file__).resolve().parents[1].parent
FAST = ["--backend", "numpy", "--quiet", "--sphere", "octahedron:0", "--partitions", "2"]
sys.path.insert(0, str(Path(__file__).resolve().parent / "formats"))
from ramps import finishes  # noqa: E402 -- the format tests' helper for calls that could block
from test_cli import assert_one_line_error, evaluate  # noqa: E402 -- the command-line tests' runner


def blob(n=12, seed=0) -> np.ndarray:
    return np.random.default_rng(seed).random((n, n, n)).astype(np.float32)


@pytest.fixture
def volume(tmp_path) -> Path:
    path = tmp_path / "blob.npy"
    np.save(path, blob())
    return path


def one_line_error(code: int, err: str, *needles: str) -> str:
    """The one error line of a run that failed as it should: exit 2, nothing after it, no warning either."""
    assert "Warning" not in err, err
    return assert_one_line_error(code, err, *needles)


def run_cli(*args, preexec_fn=None, **streams) -> subprocess.CompletedProcess:
    """``python -m blender_viewsel evaluate ARGS`` in a subprocess (stdout and stderr piped unless given)."""
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")
    streams.setdefault("stdout", subprocess.PIPE)
    streams.setdefault("stderr", subprocess.PIPE)
    command = [sys.executable, "-m", "blender_viewsel", "evaluate", *map(str, args)]
    return subprocess.run(command, env=env, timeout=120, preexec_fn=preexec_fn, **streams)


# ----------------------------------------------------------------------------- 2. tracebacks


@pytest.mark.parametrize("dtype", ["(2,3", "(999999999999,)f4"])
def test_dtype_that_numpy_cannot_parse(capsys, tmp_path, dtype):
    path = tmp_path / "v.raw"
    path.write_bytes(bytes(8**3 * 4))
    code, _, err = evaluate(capsys, path, "--shape", "8,8,8", "--dtype", dtype, *FAST)
    one_line_error(code, err, "v.raw", "--dtype")


@pytest.mark.parametrize("bins", [2**31, 2**40, 10**9])
def test_too_many_bins_blames_the_bins(capsys, volume, bins):
    code, _, err = evaluate(capsys, volume, "--bins", bins, *FAST)
    line = one_line_error(code, err, "--bins", str(bins))
    assert "--max-resolution" not in line and "memory" not in line


def test_value_index_past_int32():
    # The index of a table or histogram with more than 2^31 entries must not wrap around.
    index = value_index(np.array([0.0, 0.5, 1.0]), 0.0, 1.0, 2**32, 2**32, np.floor)
    assert index.tolist() == [0, 2**31, 2**32 - 1]
    assert value_index(np.array([0.0, 1.0]), 0.0, 1.0, 255, 256, np.floor).dtype == np.int32


def test_bins_limit_is_checked_by_the_core():
    with pytest.raises(ViewselError, match=f"--bins must be at most {noteworthiness.MAX_BINS}"):
        noteworthiness.value_information(blob(), noteworthiness.MAX_BINS + 1)


def test_sigint_during_start_up(capsys, monkeypatch):
    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["evaluate", "x.npy"]) == 130
    assert capsys.readouterr().err.strip() == "cancelled"


def _good_args(tmp_path) -> list:
    path = tmp_path / "blob.npy"
    np.save(path, blob())
    return [path, *FAST, "--json", tmp_path / "r.json"]


def test_closed_stdout_reader(tmp_path):
    # `| head -c 0`: the reader is gone before the table is written.
    read, write = os.pipe()
    os.close(read)
    try:
        proc = run_cli(*_good_args(tmp_path), stdout=write, text=True)
    finally:
        os.close(write)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == "error: cannot write to standard output (Broken pipe)"
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
    assert json.loads((tmp_path / "r.json").read_text())["best"] >= 0  # the files are still written


def test_full_stdout(tmp_path):
    with open("/dev/full", "w") as full:
        proc = run_cli(*_good_args(tmp_path), stdout=full, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == "error: cannot write to standard output (No space left on device)"
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
    assert json.loads((tmp_path / "r.json").read_text())["best"] >= 0


def test_closed_stderr(tmp_path):
    # `2>&-`: nowhere to say anything, but the exit code still tells, and no file takes stderr's place.
    def close_stderr():
        os.close(2)

    proc = run_cli(*_good_args(tmp_path), stderr=None, preexec_fn=close_stderr, text=True)
    assert proc.returncode == 0
    assert "best view:" in proc.stdout and "backend:" not in proc.stdout and "wrote" not in proc.stdout
    json.loads((tmp_path / "r.json").read_text())
    proc = run_cli(tmp_path / "missing.npy", "--quiet", stderr=None, preexec_fn=close_stderr, text=True)
    assert proc.returncode == 2 and proc.stdout == ""


# ----------------------------------------------------------------------------- 3. hangs


def test_fifo_as_importance_or_directions(capsys, volume, tmp_path):
    fifo = tmp_path / "pipe.npy"
    os.mkfifo(fifo)
    for option in ("--importance", "--directions"):
        code, _, err = finishes(lambda option=option: evaluate(capsys, volume, option, fifo, "--backend", "numpy"),
                                [fifo])  # fmt: skip
        one_line_error(code, err, "pipe.npy", "only regular files are read")


def test_folder_as_directions(capsys, volume, tmp_path):
    folder = tmp_path / "dirs.npy"
    folder.mkdir()
    code, _, err = evaluate(capsys, volume, "--directions", folder, "--backend", "numpy")
    one_line_error(code, err, "dirs.npy", "is a directory, not a file")


# ----------------------------------------------------------------------------- 4. lost data


def test_a_failed_write_keeps_the_earlier_result(tmp_path):
    path = tmp_path / "blob.npy"
    np.save(path, blob())
    out = tmp_path / "r.json"
    args = [path, "--backend", "numpy", "--quiet", "--sphere", "octahedron:1", "--no-timings", "--json", out]
    assert run_cli(*args).returncode == 0
    good = out.read_bytes()
    assert len(good) > 4096

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG from write(), not death by signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    proc = run_cli(*args[:-2], "--partitions", "3", "--json", out, preexec_fn=small_files, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == f"error: {out}: cannot write result (File too large)"
    assert out.read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blob.npy", "r.json"]


@pytest.mark.parametrize("which", ["volume", "importance", "directions", "series member"])
def test_json_over_an_input_is_refused(capsys, tmp_path, which):
    volume = tmp_path / "blob.npy"
    np.save(volume, blob())
    extra, target = [], volume
    if which == "importance":
        target = tmp_path / "imp.npy"
        np.save(target, blob(seed=1))
        extra = ["--importance", target]
    elif which == "directions":
        target = tmp_path / "dirs.npy"
        np.save(target, np.eye(3))
        extra = ["--directions", target]
    elif which == "series member":
        np.save(tmp_path / "t1.npy", blob())
        np.save(tmp_path / "t2.npy", blob(seed=2))
        volume, target = tmp_path, tmp_path / "t2.npy"
    before = target.read_bytes()
    where = [] if which == "directions" else ["--sphere", "octahedron:0"]
    code, _, err = evaluate(capsys, volume, *extra, *where, "--backend", "numpy", "--quiet", "--json", target)
    one_line_error(code, err, target.name, "--json would overwrite an input")
    assert target.read_bytes() == before


# ----------------------------------------------------------------------------- 5. silent wrong results


def test_complex_directions_refused(capsys, volume, tmp_path):
    with pytest.raises(ViewselError, match="directions must be real numbers, got complex128"):
        from_directions(np.eye(3) + 1j, "d.npy")
    path = tmp_path / "complex.npy"
    np.save(path, np.eye(3) * (1 + 1j))
    code, _, err = evaluate(capsys, volume, "--directions", path, "--backend", "numpy")
    one_line_error(code, err, "complex.npy", "real numbers")


def test_a_file_beside_a_numbered_sibling(capsys, tmp_path):
    np.save(tmp_path / "scan1.npy", blob())
    np.save(tmp_path / "scan2.npy", blob(seed=3))
    out = tmp_path / "r.json"
    code, _, err = evaluate(capsys, tmp_path / "scan1.npy", *FAST, "--json", out)
    assert code == 0, err
    notes = [line for line in err.splitlines() if line.startswith("note: scan1.npy")]
    assert len(notes) == 1 and "2 steps" in notes[0] and "--no-series" in notes[0], err
    result = json.loads(out.read_text())
    assert len(result["steps"]) == 2 and notes[0][len("note: ") :] in result["notes"]
    code, _, err = evaluate(capsys, tmp_path / "scan1.npy", *FAST, "--json", out, "--no-series")
    assert code == 0, err
    result = json.loads(out.read_text())
    assert "steps" not in result and result["source"].endswith("scan1.npy") and "note: scan1.npy" not in err


def test_no_series_is_for_one_file(capsys, tmp_path):
    for name in ("a1.npy", "a2.npy"):
        np.save(tmp_path / name, blob())
    np.save(tmp_path / "four.npy", np.stack([blob(), blob(seed=1)], axis=-1))
    code, _, err = evaluate(capsys, tmp_path / "a1.npy", tmp_path / "a2.npy", "--no-series", *FAST)
    one_line_error(code, err, "--no-series", "one file")
    code, _, err = evaluate(capsys, tmp_path / "four.npy", "--no-series", *FAST)
    one_line_error(code, err, "four.npy", "2 steps", "--step")
    code, _, err = evaluate(capsys, tmp_path / "four.npy", "--no-series", "--step", "1", *FAST)
    assert code == 0, err


def test_a_gap_names_the_file_and_the_frame(capsys, tmp_path):
    for number in (1, 2, 4):
        np.save(tmp_path / f"s_{number}.npy", blob(seed=number))
    code, _, err = evaluate(capsys, tmp_path / "s_1.npy", *FAST)
    line = one_line_error(code, err, f"{tmp_path / 's_1.npy'}: ", "frame 3", "no s_3.npy")
    assert line.startswith(f"error: {tmp_path / 's_1.npy'}: ")


# ----------------------------------------------------------------------------- 6. misleading messages


def test_json_below_a_file(capsys, volume, tmp_path):
    (tmp_path / "afile").write_text("x")
    code, _, err = evaluate(capsys, volume, *FAST, "--json", tmp_path / "afile" / "r.json")
    line = one_line_error(code, err, "afile is a file, not a folder")
    assert "File exists" not in line


def test_python_warnings_become_one_line_notes(capsys, volume, monkeypatch):
    views_of = cli.views_of

    def warning_views_of(args):
        warnings.warn("something odd\non two lines", UserWarning, stacklevel=1)
        return views_of(args)

    monkeypatch.setattr(cli, "views_of", warning_views_of)
    code, out, err = evaluate(capsys, volume, *FAST)
    assert code == 0, err
    assert "note: UserWarning: something odd" in err.splitlines()
    assert "on two lines" not in err and "warnings.warn" not in err


def test_library_messages_reach_the_command_line_as_notes(capsys, tmp_path):
    import nibabel

    path = tmp_path / "zero_pixdim.nii"
    image = nibabel.Nifti1Image(blob(), None)
    image.header["pixdim"][1:4] = 0
    nibabel.save(image, str(path))
    code, _, err = evaluate(capsys, path, *FAST)
    assert code == 0, err
    assert any(line.startswith("note: nibabel: pixdim[1,2,3] should be non-zero") for line in err.splitlines()), err


# ----------------------------------------------------------------------------- 8. minor


@pytest.mark.parametrize("option", ["--json", "--plot", "--map", "--blend"])
def test_empty_output_name(capsys, volume, option):
    code, _, err = evaluate(capsys, volume, *FAST, option, "")
    one_line_error(code, err, f"{option} is empty")


def test_plot_needs_a_series(capsys, volume, tmp_path):
    code, _, err = evaluate(capsys, volume, *FAST, "--plot", tmp_path / "p.png")
    one_line_error(code, err, "--plot", "time series", "blob.npy")


def test_plot_and_json_paths_are_checked_before_the_work(capsys, tmp_path, monkeypatch):
    from blender_viewsel.core import timevarying

    for step in range(2):
        np.save(tmp_path / f"t{step}.npy", blob(seed=step))
    (tmp_path / "afile").write_text("x")
    monkeypatch.setattr(timevarying, "evaluate_series", lambda *a, **k: pytest.fail("the series was scored"))
    for option in ("--plot", "--json"):
        code, _, err = evaluate(capsys, tmp_path / "t0.npy", tmp_path / "t1.npy", *FAST, option,
                                tmp_path / "afile" / "x")  # fmt: skip
        one_line_error(code, err, option, "afile is a file, not a folder")
    monkeypatch.undo()
    plot, out = tmp_path / "new" / "plot.png", tmp_path / "other" / "r.json"
    code, _, err = evaluate(capsys, tmp_path / "t0.npy", tmp_path / "t1.npy", *FAST, "--plot", plot, "--json", out)
    assert code == 0, err
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and json.loads(out.read_text())["steps"]
    assert f"wrote {plot}" in err and f"wrote {out}" in err  # every file written is said


def test_an_output_folder_that_cannot_be_written_is_refused_first(capsys, volume, tmp_path, monkeypatch):
    # NOTE: root writes anywhere, so the answer of a read-only folder is simulated where the OS gives it.
    locked = tmp_path / "locked"
    locked.mkdir()
    access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: Path(path) != locked and access(path, mode, **kw))
    code, out, err = evaluate(capsys, volume, *FAST, "--json", locked / "new" / "r.json")
    one_line_error(code, err, "cannot write --json", "locked is not writable")
    assert out == ""  # refused before the work: no table


@pytest.mark.parametrize("option,value", [("--resolution", "0"), ("--resolution", "7"), ("--samples", "0")])
def test_render_sizes(capsys, volume, option, value):
    code, _, err = evaluate(capsys, volume, *FAST, option, value)
    one_line_error(
        code, err, f"{option} must be in [8, 65536]" if option == "--resolution" else f"{option} must be at least"
    )
