# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluation on a real Dask cluster: a scheduler and 2 worker processes on 127.0.0.1, started once here.

A cluster run must give the Result a local run gives (numbers within 1e-9, the JSON the same but for
``backend``, ``notes`` and ``settings.scheduler``), survive a worker killed mid-run, say in one line
what went wrong (an unreachable scheduler, a file a worker cannot read, Dask not installed), and
leave no task behind when it is stopped.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from blender_viewsel import cli  # noqa: E402
from blender_viewsel.core import measures, series, timevarying  # noqa: E402
from blender_viewsel.core.errors import ViewselError  # noqa: E402
from blender_viewsel.core.formats import read_volume  # noqa: E402
from blender_viewsel.core.pipeline import evaluate, run  # noqa: E402
from blender_viewsel.core.settings import SeriesOptions, Settings  # noqa: E402
from blender_viewsel.core.transfer_function import parse_transfer_function  # noqa: E402
from blender_viewsel.core.view_sphere import parse_sphere  # noqa: E402
from blender_viewsel.gpu import NumpyBackend, VolumeFields  # noqa: E402
from blender_viewsel.runs import cluster  # noqa: E402
from blender_viewsel.runs.cluster_tasks import StepSource  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "data"
CASES = json.loads((ROOT / "tests" / "golden" / "cases.json").read_text())  # command lines on the bundled data
SPHERE = parse_sphere("octahedron:1")  # 32 views
TF = parse_transfer_function("tent:0.5")
# What may differ between a cluster run's JSON and a local run's.
CLUSTER_KEYS = ("backend", "notes")


def blobs(steps: int, n: int) -> list[np.ndarray]:
    """Two Gaussian blobs circling the centre, a quarter turn over the series."""
    g = (np.arange(n, dtype=np.float32) + 0.5) / n
    x, y, z = g[:, None, None], g[None, :, None], g[None, None, :]
    out = []
    for i in range(steps):
        angle = 0.5 * np.pi * i / max(1, steps - 1)
        data = np.zeros((n, n, n), dtype=np.float32)
        for k, radius in enumerate((0.14, 0.1)):
            cx, cy = 0.5 + 0.25 * np.cos(angle + np.pi * k), 0.5 + 0.25 * np.sin(angle + np.pi * k)
            data += np.exp(-((x - cx) ** 2 + (y - cy) ** 2 + (z - 0.45) ** 2) / (2 * radius**2))
        out.append(data)
    return out


@pytest.fixture(scope="module")
def dask_cluster():
    """A scheduler and 2 worker processes on 127.0.0.1 (one task thread each); a client that watches them."""
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0",
            silence_logs=50,
        ) as local,
        distributed.Client(local, set_as_default=False) as watcher,
    ):  # fmt: skip
        yield local.scheduler_address, watcher


@pytest.fixture(scope="module")
def connected(dask_cluster):
    """The engine's own connection to that scheduler, as ``--scheduler tcp://...`` makes it."""
    with cluster.connect(dask_cluster[0]) as connection:
        yield connection


@pytest.fixture(scope="module")
def series_folder(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("series")
    for i, data in enumerate(blobs(6, 20)):
        np.save(folder / f"blobs_{i:02d}.npy", data)
    return folder


def _close(a, b, where="") -> None:
    """Every number of ``a`` and ``b`` (nested dicts and lists) within 1e-9; everything else equal."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _close(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{where}[{k}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert b == pytest.approx(a, abs=1e-9, nan_ok=True), where
    else:
        assert a == b, where


def assert_same_result(local, remote, scheduler: str) -> None:
    """The JSON alike but for backend, notes and settings.scheduler; every number within 1e-9."""
    a, b = local.to_dict(timings=False), remote.to_dict(timings=False)
    assert b["settings"].pop("scheduler") == scheduler
    assert any("Dask cluster" in note for note in b["notes"])
    for key in CLUSTER_KEYS:
        a.pop(key), b.pop(key)
    assert a == b
    exact_a, exact_b = dataclasses.asdict(local), dataclasses.asdict(remote)
    del exact_b["settings"]["scheduler"]
    for key in (*CLUSTER_KEYS, "timings"):
        exact_a.pop(key), exact_b.pop(key)
    _close(exact_a, exact_b)


# ----------------------------------------------------------------------------- the same result


def test_series_on_the_cluster_is_the_local_result(connected, series_folder):
    options = SeriesOptions(k=0.8, segments=2)
    settings = Settings(partitions=3, max_resolution=16)  # downsampled copies: their notes and shapes travel too
    steps = series.read_series(series_folder)
    local = run(timevarying.evaluate_series(steps, TF, SPHERE, NumpyBackend(), settings, options))
    sources = cluster.series_sources(series_folder)
    remote = run(cluster.evaluate_series(connected, sources, TF, SPHERE, settings, options))
    assert_same_result(local, remote, connected.scheduler)
    assert remote.series is not None and len(remote.series.steps) == 6
    assert "numpy on 2 Dask workers" in remote.backend


def test_a_netcdf_series_read_whole_by_each_worker(connected):
    tf = parse_transfer_function("0.3:0,0.7:0.8")
    steps = series.read_series(DATA / "contour.cdf", grid="T")
    local = run(timevarying.evaluate_series(steps, tf, SPHERE, NumpyBackend()))
    sources = cluster.series_sources(DATA / "contour.cdf", grid="T")
    assert [s.whole for s in sources] == [True]  # one file, counted by the worker that reads it
    remote = run(cluster.evaluate_series(connected, sources, tf, SPHERE))
    assert_same_result(local, remote, connected.scheduler)


@pytest.mark.parametrize(
    "budget, method",
    [(None, "exact"), (2048, "blocks, merging loss")],  # 3 tasks of atoms; blocks with sampled voxels
)
def test_single_volume_on_the_cluster_is_the_local_result(connected, tmp_path, budget, method):
    path = tmp_path / "blobs.npy"
    np.save(path, blobs(1, 40)[0] + 0.02)  # every voxel kept: 64000 atoms when exact
    settings = Settings(partitions=4, atom_budget=budget)
    tf = parse_transfer_function("ramp", (0.0, 2.0))
    local = run(evaluate(read_volume(path), tf, SPHERE, NumpyBackend(), settings))
    remote = run(cluster.evaluate_volume(connected, functools.partial(read_volume, path), tf, SPHERE, settings))
    assert method in remote.settings["js_method"]
    if budget is None:
        assert cluster.atom_tasks(remote.settings["atoms"]) == 3
    assert_same_result(local, remote, connected.scheduler)


def test_importance_travels_with_the_volume(connected):
    from blender_viewsel.core.formats import read_importance

    settings = Settings(max_resolution=32, importance_mode="replace")
    volume = read_volume(DATA / "tooth.nrrd")
    local = run(evaluate(volume, TF, SPHERE, NumpyBackend(), settings, read_importance(DATA / "tooth.nrrd", volume)))
    read = functools.partial(read_volume, DATA / "tooth.nrrd")
    weigh = functools.partial(read_importance, DATA / "tooth.nrrd")
    remote = run(cluster.evaluate_volume(connected, read, TF, SPHERE, settings, read_importance=weigh))
    assert remote.settings["importance"] == str(DATA / "tooth.nrrd")
    assert_same_result(local, remote, connected.scheduler)


def test_partial_matrices_of_atom_chunks_add_up_to_the_whole():
    rng = np.random.default_rng(3)
    masses = rng.random((24, 3 * cluster.ATOMS_PER_TASK + 999)).astype(np.float32) ** 4
    probabilities = masses / masses.sum(axis=1, keepdims=True)
    edges = [cluster.ATOMS_PER_TASK * k for k in range(cluster.atom_tasks(probabilities.shape[1]))]
    ends = [*edges[1:], None]
    parts = [measures.js_matrix(np.ascontiguousarray(probabilities[:, a:b])) for a, b in zip(edges, ends, strict=True)]
    assert len(parts) == 3
    assert np.abs(np.clip(sum(parts), 0, 2) - measures.js_matrix(probabilities)).max() < 1e-12


def test_view_groups_cut_only_where_the_sweep_side_changes():
    from blender_viewsel.core.visibility import sweep_geometry

    sphere = parse_sphere("octahedron:2")
    backend = NumpyBackend()
    backend.open(VolumeFields(np.zeros((4, 4, 4), np.float32)))
    order = backend.sweep_order(sphere.directions)
    groups = cluster.view_groups(order, sphere.directions, (1.0, 1.0, 1.0), 4)
    assert len(groups) > 1
    assert np.array_equal(np.concatenate(groups), order)
    side = [(g.axis, g.reverse) for g in (sweep_geometry(d, (1, 1, 1)) for d in sphere.directions)]
    for before, after in zip(groups[:-1], groups[1:], strict=True):
        assert side[before[-1]] != side[after[0]]


def test_series_sources_are_the_steps_read_series_reads(series_folder, tmp_path):
    four_d = tmp_path / "four.npy"
    np.save(four_d, np.stack(blobs(3, 8), axis=-1))
    for given in ([series_folder], [series_folder / "blobs_03.npy"], [four_d], sorted(series_folder.glob("*.npy"))):
        sources = cluster.series_sources(given if len(given) > 1 else given[0])
        read = series.read_series(given)
        assert [(s.path, s.step) for s in sources] == [(v.source, v.step if s.step is not None else None)
                                                      for v, s in zip(read, sources, strict=True)]  # fmt: skip


# ----------------------------------------------------------------------------- faults


def _drain_killing(generator, watcher, when, victim) -> object:
    """Run ``generator`` to its Result; at the first Progress ``when(progress)`` holds, kill ``victim(watcher)``'s
    process (SIGKILL, mid-run). Bounded: a run that hangs fails the test after 90 s."""
    pids = watcher.run(os.getpid)
    killed = []

    def drain():
        while True:
            try:
                progress = next(generator)
            except StopIteration as stop:
                return stop.value
            if not killed and when(progress):
                worker = victim(watcher)
                if worker is not None:
                    killed.append(worker)
                    os.kill(pids[worker], signal.SIGKILL)

    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        result = pool.submit(drain).result(timeout=90)
    assert killed and killed[0] not in watcher.nthreads()  # that worker process is gone
    watcher.wait_for_workers(2, timeout=30)  # and its nanny started another
    return result


def test_a_worker_killed_mid_sweep_is_replaced_and_the_result_is_the_same(connected, dask_cluster, series_folder):
    _, watcher = dask_cluster
    sphere = parse_sphere("octahedron:2")  # 128 views: a step's sweep takes a while
    local = run(timevarying.evaluate_series(series.read_series(series_folder), TF, sphere, NumpyBackend()))

    def sweeping(watcher):  # a worker in the middle of sweeping a step
        busy = [w for w, keys in watcher.processing().items() if any("sweep" in k for k in keys)]
        return busy[0] if busy else None

    generator = cluster.evaluate_series(connected, cluster.series_sources(series_folder), TF, sphere)
    remote = _drain_killing(generator, watcher, lambda p: p.message.startswith("step"), sweeping)
    assert_same_result(local, remote, connected.scheduler)


def test_atoms_a_killed_worker_held_are_sent_again(connected, dask_cluster, tmp_path):
    _, watcher = dask_cluster
    path = tmp_path / "blobs.npy"
    np.save(path, blobs(1, 48)[0] + 0.02)  # 110592 atoms: 6 tasks of the JS matrix
    tf, sphere = parse_transfer_function("ramp", (0.0, 2.0)), parse_sphere("octahedron:2")
    local = run(evaluate(read_volume(path), tf, sphere, NumpyBackend()))

    def holding_most(watcher):  # the worker with the most chunks of atoms (scattered: Dask cannot rerun them)
        held = watcher.has_what()
        return max(held, key=lambda w: len(held[w]))

    before = connected.counters["rescattered"]
    generator = cluster.evaluate_volume(connected, functools.partial(read_volume, path), tf, sphere)
    first_part = lambda p: p.message == "view distances" and p.fraction > 0.9  # noqa: E731
    remote = _drain_killing(generator, watcher, first_part, holding_most)
    assert connected.counters["rescattered"] > before
    assert_same_result(local, remote, connected.scheduler)


def test_unreachable_scheduler_is_one_line_within_the_timeout():
    started = time.perf_counter()
    with pytest.raises(ViewselError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9 within 1 s"):
        with cluster.connect("tcp://127.0.0.1:9", timeout=1):
            pass
    assert time.perf_counter() - started < 10


def test_a_file_a_worker_cannot_read_is_the_local_error(connected, series_folder, tmp_path):
    broken = tmp_path / "broken"
    broken.mkdir()
    for path in sorted(series_folder.glob("*.npy")):
        (broken / path.name).write_bytes(path.read_bytes())
    (broken / "blobs_03.npy").write_bytes(b"\x93NUMPY not really")
    with pytest.raises(ViewselError) as locally:
        series.read_series(broken)
    with pytest.raises(ViewselError) as remotely:
        run(cluster.evaluate_series(connected, cluster.series_sources(broken), TF, SPHERE))
    assert str(remotely.value) == str(locally.value)
    assert remotely.value.path == str(broken / "blobs_03.npy")


def _our_tasks(dask_scheduler) -> list[str]:
    return [str(key) for key in dask_scheduler.tasks if str(key).startswith("viewsel-")]


def assert_no_tasks_left(watcher, before: list[str]) -> None:
    """Within 10 s, the scheduler holds no task of this package but those it held ``before`` the run."""
    deadline = time.monotonic() + 10
    while set(watcher.run_on_scheduler(_our_tasks)) - set(before) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert set(watcher.run_on_scheduler(_our_tasks)) - set(before) == set()


def test_stopping_a_run_cancels_its_tasks(connected, dask_cluster, series_folder):
    _, watcher = dask_cluster
    before = watcher.run_on_scheduler(_our_tasks)
    generator = cluster.evaluate_series(
        connected, cluster.series_sources(series_folder), TF, parse_sphere("octahedron:2")
    )
    for progress in generator:
        if progress.message.startswith("kept voxels"):
            break
    generator.close()  # what Ctrl-C does to the run, through the CLI's drain
    assert_no_tasks_left(watcher, before)


def test_without_dask_the_scheduler_option_says_what_to_install(hide_module):
    hide_module("distributed")
    with pytest.raises(ViewselError, match=r"pip install 'dask\[distributed\]'"):
        with cluster.connect("local:2"):
            pass


def test_progress_is_fed_by_finished_tasks(connected, series_folder):
    progress = list(cluster.evaluate_series(connected, cluster.series_sources(series_folder), TF, SPHERE))
    fractions = [p.fraction for p in progress]
    assert fractions == sorted(fractions) and fractions[-1] >= 0.97
    assert [p.message for p in progress if p.message.startswith("step")] == [f"step {i}/6" for i in range(1, 7)]


def test_local_n_starts_its_own_workers():
    with cluster.connect("local:1") as connection:
        assert connection.workers == 1 and connection.local is not None
        path = StepSource(str(DATA / "tooth.nrrd"))
        assert path.read()[0].shape == (103, 94, 161)
    with pytest.raises(ViewselError, match="local:N needs a number of workers"):
        cluster._local_workers("local:zero")


# ----------------------------------------------------------------------------- the command line


def _main(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _json_without_cluster_keys(path: Path) -> dict:
    data = json.loads(path.read_text())
    for key in CLUSTER_KEYS:
        data.pop(key)
    data["settings"].pop("scheduler", None)
    return data


@pytest.mark.parametrize("case", ["contour_T", "tooth_small"])
def test_cli_cluster_json_differs_only_in_backend_notes_and_scheduler(
    capsys, dask_cluster, tmp_path, monkeypatch, case
):
    address, _ = dask_cluster
    monkeypatch.chdir(ROOT)  # the cases name data/... as recorded, from the repository root
    argv = ["evaluate", *CASES[case], "--backend", "numpy", "--no-timings", "--quiet"]
    assert _main(capsys, *argv, "--json", tmp_path / "local.json")[0] == 0
    code, out, err = _main(capsys, *argv, "--json", tmp_path / "cluster.json", "--scheduler", address)
    assert code == 0, err
    assert f"scheduler: {address}, 2 workers" in err and "Dask cluster" in err
    cluster_json = json.loads((tmp_path / "cluster.json").read_text())
    assert cluster_json["settings"]["scheduler"] == address
    assert cluster_json["backend"] == "numpy on 2 Dask workers"
    assert _json_without_cluster_keys(tmp_path / "cluster.json") == _json_without_cluster_keys(tmp_path / "local.json")


def _one_line_error(code: int, err: str) -> str:
    assert code == cli.EXIT_BAD_INPUT and "Traceback" not in err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and err.rstrip("\n").splitlines()[-1] == errors[0], err
    return errors[0]


def test_cli_unreachable_scheduler_exits_2_within_the_timeout(capsys, tmp_path):
    started = time.perf_counter()
    code, _, err = _main(
        capsys, "evaluate", DATA / "tooth.nrrd", "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "1",
        "--json", tmp_path / "r.json",
    )  # fmt: skip
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9 within 1 s" in _one_line_error(code, err)
    assert time.perf_counter() - started < 10 and not (tmp_path / "r.json").exists()


def test_cli_without_dask_says_what_to_install(capsys, hide_module):
    hide_module("distributed")
    code, _, err = _main(capsys, "evaluate", DATA / "tooth.nrrd", "--scheduler", "local:2")
    assert "pip install 'dask[distributed]'" in _one_line_error(code, err)


def test_cli_ctrl_c_cancels_the_tasks_and_writes_nothing(capsys, dask_cluster, series_folder, tmp_path, monkeypatch):
    address, watcher = dask_cluster
    update = cli.ProgressBar.update

    def interrupted(self, fraction, message, force=False):
        if message.startswith("step"):
            raise KeyboardInterrupt  # Ctrl-C while the steps are swept
        update(self, fraction, message, force)

    monkeypatch.setattr(cli.ProgressBar, "update", interrupted)
    out = tmp_path / "r.json"
    before = watcher.run_on_scheduler(_our_tasks)
    code, _, err = _main(
        capsys, "evaluate", series_folder, "--sphere", "octahedron:2", "--scheduler", address, "--json", out
    )
    assert code == 130 and "cancelled" in err
    assert not out.exists() and not list(tmp_path.iterdir())
    assert_no_tasks_left(watcher, before)


def test_cli_batch_locally_and_on_the_cluster(capsys, dask_cluster, series_folder, tmp_path):
    address, _ = dask_cluster
    folder = tmp_path / "scans"
    folder.mkdir()
    for name in ("blobs_00.npy", "blobs_05.npy"):
        (folder / name.replace("blobs", "scan")).write_bytes((series_folder / name).read_bytes())
    (folder / "scan_03.npy").write_bytes(b"\x93NUMPY not really")
    argv = ["evaluate-batch", folder, "--sphere", "octahedron:1", "--backend", "numpy", "--no-timings", "--quiet"]
    local_code, local_out, local_err = _main(capsys, *argv, "--out", tmp_path / "local")
    code, out, err = _main(capsys, *argv, "--out", tmp_path / "cluster", "--scheduler", address)
    assert local_code == code == cli.EXIT_BAD_INPUT  # one volume failed; the others are written
    assert local_out == out and "scan_03.npy" in out and out.count(" ok ") == 2
    bad = str(folder / "scan_03.npy")
    assert [line for line in local_err.splitlines() if bad in line] == [
        line for line in err.splitlines() if bad in line
    ]
    for name in ("scan_00.npy.json", "scan_05.npy.json"):
        assert _json_without_cluster_keys(tmp_path / "cluster" / name) == _json_without_cluster_keys(
            tmp_path / "local" / name
        )
    summary = (tmp_path / "cluster" / "summary.tsv").read_text().splitlines()
    assert summary[0].split("\t")[:2] == ["volume", "status"] and len(summary) == 4
    assert summary == (tmp_path / "local" / "summary.tsv").read_text().splitlines()
    assert not (tmp_path / "cluster" / "scan_03.npy.json").exists()
