# SPDX-License-Identifier: GPL-3.0-or-later
""".vdb: round trips with write_vdb, grid choice, damaged files, and finding openvdb."""

from __future__ import annotations

import ast
import importlib.util
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from ramps import SHAPE, assert_ramp, expect_error, finishes, peak_allocation, ramp, saved

from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.formats import common, read_volume
from blender_viewsel.core.formats import vdb as vdb_format
from blender_viewsel.core.formats.vdb import import_openvdb, list_grids, write_vdb
from blender_viewsel.core.volume import VolumeData


@pytest.fixture(scope="module")
def vdb():
    try:
        return import_openvdb()
    except ViewselError as e:
        pytest.skip(f"openvdb module not available ({e}); install the bpy wheel to run VDB tests")


def test_vdb_round_trip_anisotropic_with_origin(tmp_path, vdb):
    p = tmp_path / "ramp.vdb"
    volume = VolumeData(ramp() + 1, spacing=(0.5, 2.0, 3.0), origin=(1.0, -2.0, 4.0), name="ramp")
    write_vdb(volume, p)
    v = read_volume(p)
    assert_ramp(v, 1)
    assert v.spacing == (0.5, 2.0, 3.0)
    assert v.origin == (1.0, -2.0, 4.0)
    assert v.name == "ramp" and v.step is None and v.notes == ()
    assert list_grids(p) == ["density"]
    meta = vdb.readAllGridMetadata(str(p))[0]
    assert type(meta).__name__ == "FloatGrid" and meta.gridClass == "fog volume"


def test_vdb_round_trip_keeps_zero_borders(tmp_path, vdb):
    # VDB leaves zero (background) voxels inactive; write_vdb records the dense box so the shape survives.
    p = tmp_path / "blob.vdb"
    data = np.zeros(SHAPE, np.float32)
    data[1:3, 2:4, 2:5] = ramp()[1:3, 2:4, 2:5] + 1
    write_vdb(VolumeData(data, spacing=(1.0, 1.0, 2.0), origin=(5.0, 5.0, 5.0)), p)
    v = read_volume(p)
    np.testing.assert_array_equal(v.data, data)
    assert v.origin == (5.0, 5.0, 5.0)


def test_vdb_foreign_file_uses_active_bounding_box(tmp_path, vdb):
    # A grid written without write_vdb's metadata, offset to negative indices, as Houdini files are.
    p = tmp_path / "foreign.vdb"
    g = vdb.FloatGrid()
    g.copyFromArray(ramp() + 1, ijk=(-3, 2, -10))
    g.transform = vdb.createLinearTransform(0.25)
    g.name = "density"
    vdb.write(str(p), [g])
    v = read_volume(p)
    assert_ramp(v, 1)
    assert v.spacing == (0.25, 0.25, 0.25)
    assert v.origin == (-0.75, 0.5, -2.5)


def _multi_grid_file(vdb, path: Path, names_and_kinds) -> Path:
    grids = []
    for i, (name, kind) in enumerate(names_and_kinds):
        g = getattr(vdb, kind)()
        if kind == "Vec3SGrid":
            g.copyFromArray(np.ones(SHAPE + (3,), np.float32))
        else:
            g.copyFromArray((ramp() + 1 + 1000 * i).astype(np.float64 if kind == "DoubleGrid" else np.float32))
        g.name = name
        grids.append(g)
    vdb.write(str(path), grids)
    return path


def test_vdb_grid_selection(tmp_path, vdb):
    p = _multi_grid_file(vdb, tmp_path / "multi.vdb", [("temperature", "FloatGrid"), ("density", "FloatGrid")])
    assert sorted(list_grids(p)) == ["density", "temperature"]
    assert_ramp(read_volume(p), 1001)  # density by default
    assert_ramp(read_volume(p, grid="temperature"), 1)
    err = expect_error(p, r"no grid 'foo' \(grids: ", grid="foo")
    assert "temperature" in str(err) and "density" in str(err)


def test_vdb_default_is_the_only_float_grid(tmp_path, vdb):
    p = _multi_grid_file(vdb, tmp_path / "one.vdb", [("velocity", "Vec3SGrid"), ("heat", "DoubleGrid")])
    assert_ramp(read_volume(p), 1001)
    expect_error(p, "only scalar grids", grid="velocity")
    q = _multi_grid_file(vdb, tmp_path / "two.vdb", [("heat", "FloatGrid"), ("fuel", "FloatGrid")])
    err = expect_error(q, r"pick one with --grid \(grids: ")
    assert "heat" in str(err) and "fuel" in str(err)


def test_vdb_empty_grid(tmp_path, vdb):
    p = tmp_path / "empty.vdb"
    write_vdb(VolumeData(np.zeros(SHAPE, np.float32)), p)
    expect_error(p, "no active voxels")


def test_vdb_step_refused(tmp_path, vdb):
    p = write_vdb(VolumeData(ramp() + 1), tmp_path / "v.vdb")
    expect_error(p, "not a time series", step=1)


def test_vdb_truncated_and_garbage(tmp_path, vdb):
    rng = np.random.default_rng(1)
    p = write_vdb(VolumeData(rng.random((24, 24, 24), dtype=np.float32) + 0.5), tmp_path / "cut.vdb")
    raw = p.read_bytes()
    # Cuts in the header, the descriptors, a grid's metadata and its tree (the last once made openvdb hang).
    for n in (0, 8, 40, 100, 130, 300, len(raw) // 2, len(raw) - 1):
        p.write_bytes(raw[:n])
        expect_error(p, "OpenVDB|no grids")
    g = tmp_path / "garbage.vdb"
    g.write_bytes(rng.integers(0, 256, 4000, dtype=np.uint8).tobytes())
    expect_error(g, "cannot read as OpenVDB")
    with pytest.raises(ViewselError, match="cannot read as OpenVDB") as info:
        list_grids(g)
    assert "garbage.vdb" in str(info.value)


def test_list_grids_needs_vdb(tmp_path):
    p = saved(tmp_path / "v.npy", ramp())
    with pytest.raises(ViewselError, match="only .vdb") as info:
        list_grids(p)
    assert "v.npy" in str(info.value)


def test_write_vdb_unwritable(tmp_path, vdb):
    target = tmp_path / "no" / "such" / "dir" / "out.vdb"
    with pytest.raises(ViewselError, match="cannot write VDB") as info:
        write_vdb(VolumeData(ramp() + 1), target)
    assert "out.vdb" in str(info.value)


def test_vdb_fifo_refused(tmp_path, vdb):
    fifo = tmp_path / "pipe.vdb"
    os.mkfifo(fifo)
    with pytest.raises(ViewselError, match="pipe.vdb: is a FIFO"):
        finishes(lambda: read_volume(fifo), [fifo])


def test_vdb_unreadable_is_one_line(tmp_path, vdb, monkeypatch):
    # NOTE: as root no permission bit stops open(); the refusal is simulated where the OS gives it.
    p = write_vdb(VolumeData(ramp() + 1), tmp_path / "locked.vdb")

    def refuse(path, *args, **kw):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(vdb_format, "open", refuse, raising=False)
    expect_error(p, "locked.vdb: cannot read: permission denied")


def _sparse(vdb, path, corner: int):
    grid = vdb.FloatGrid()
    grid.name = "density"
    accessor = grid.getAccessor()
    accessor.setValueOn((0, 0, 0), 1.0)
    accessor.setValueOn((corner, corner, corner), 2.0)
    vdb.write(str(path), [grid])
    return path


def test_sparse_vdb_too_large_to_read_densely_is_refused_from_its_metadata(tmp_path, vdb, monkeypatch):
    # Two voxels 800 apart: a 12 KB file whose dense copy is 801^3 float32 (1.9 GiB).
    p = _sparse(vdb, tmp_path / "sparse.vdb", 800)
    assert p.stat().st_size < 20_000
    monkeypatch.setattr(common, "available_memory", lambda: 1 << 30)
    error, peak = peak_allocation(lambda: read_volume(p))
    assert isinstance(error, ViewselError), error
    text = str(error)
    assert "sparse.vdb" in text and "801x801x801" in text and "too large to read densely" in text
    # The advice must not send the user to an option that reads the same dense grid first.
    assert "--max-resolution" in text and "cannot help" in text
    assert peak < 16 << 20


def test_vdb_beyond_the_dense_limit_is_refused_from_its_metadata(tmp_path, vdb, monkeypatch):
    p = _sparse(vdb, tmp_path / "vast.vdb", 1100)
    monkeypatch.setattr(vdb, "read", lambda *a: pytest.fail("the grid was read"))
    expect_error(p, "1101x1101x1101 voxels, too many to read densely")


def test_write_vdb_over_a_file_size_limit_keeps_the_earlier_file(tmp_path, vdb):
    # openvdb does not report a failed write: the file it leaves is checked before it replaces the old one.
    target = write_vdb(VolumeData(ramp() + 1), tmp_path / "good.vdb")
    before = target.read_bytes()
    script = (
        "import resource, signal, sys, numpy as np\n"
        "from blender_viewsel.core.errors import ViewselError\n"
        "from blender_viewsel.core.formats.vdb import import_openvdb, write_vdb\n"
        "from blender_viewsel.core.volume import VolumeData\n"
        "import_openvdb()\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))\n"
        "data = np.random.default_rng(0).random((40, 40, 40), dtype=np.float32) + 0.5\n"
        "try:\n"
        "    write_vdb(VolumeData(data), sys.argv[1])\n"
        "except ViewselError as error:\n"
        "    print(error)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(PACKAGE.parent), PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run([sys.executable, "-c", script, str(target)], capture_output=True, text=True, env=env,
                          timeout=120)  # fmt: skip
    assert "cannot write VDB" in proc.stdout and "good.vdb" in proc.stdout, proc.stdout + proc.stderr
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.vdb"]


# ----------------------------------------------------------------------------- finding openvdb

PACKAGE = Path(__file__).resolve().parents[3] / "blender_viewsel"
HAS_BPY = importlib.util.find_spec("bpy") is not None


def test_import_openvdb_without_bpy(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "openvdb", None)  # makes "import openvdb" raise ImportError
    monkeypatch.setitem(sys.modules, "bpy", None)  # and "import bpy"
    p = tmp_path / "any.vdb"
    p.write_bytes(b"x")
    err = expect_error(p, r"needs the openvdb module that ships with Blender \(pip install bpy\)")
    assert "any.vdb" in str(err)


def _python(code: str, **env) -> list[str]:
    """Run ``code`` in a fresh interpreter (a private Blender user folder); its printed lines."""
    with tempfile.TemporaryDirectory() as user:
        run = subprocess.run(
            [sys.executable, "-c", code],
            cwd=PACKAGE.parent,
            env={**os.environ, "BLENDER_USER_RESOURCES": user, **env},
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert run.returncode == 0, run.stderr
    return run.stdout.splitlines()


_FIND = """
import sys
from blender_viewsel.core.formats import vdb
print("bpy" in sys.modules)
module = vdb.import_openvdb()
print("bpy" in sys.modules, module.__file__, sys.path[0])
"""


@pytest.mark.skipif(not HAS_BPY, reason="needs the bpy module")
def test_the_bpy_modules_bundled_openvdb_is_found_without_bpy():
    # The pip bpy module keeps Blender's own openvdb bindings in its folder, off sys.path: they are loaded from
    # there, without importing bpy (the core never does) and without touching sys.path (the extension rules).
    before, after = _python(_FIND)
    assert before == "False"
    imported_bpy, module_file, first_path = after.split(" ")
    assert imported_bpy == "False"
    assert f"{os.sep}bpy{os.sep}" in module_file and Path(module_file).parent != Path(first_path)


@pytest.mark.skipif(not HAS_BPY, reason="needs the bpy module")
def test_importable_openvdb_needs_no_bpy():
    # Inside Blender openvdb imports as it is: bpy is not touched.
    bundled = Path(_python(_FIND)[1].split(" ")[1]).parent
    _, after = _python(_FIND, PYTHONPATH=str(bundled))
    assert after.split(" ")[0] == "False"


_PATH_CHANGES = ("sys.path.append", "sys.path.insert", "sys.path.extend", "site.addsitedir", "addsitedir")


def _changes_sys_path(node: ast.AST) -> bool:
    if isinstance(node, ast.Call):
        return ast.unparse(node.func) in _PATH_CHANGES
    if isinstance(node, (ast.Assign, ast.AugAssign)):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        return any(ast.unparse(t).startswith("sys.path") for t in targets)
    return False


def test_the_package_never_changes_sys_path():
    # The extension rules forbid it; the bpy module's openvdb is loaded from its file instead.
    offenders = [
        f"{path.relative_to(PACKAGE)}:{node.lineno}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
        if _changes_sys_path(node)
    ]
    assert offenders == []


def test_the_core_never_imports_blender():
    """Data flows one way: nothing under core/ may import bpy (or its parts), not even lazily."""
    core = PACKAGE / "core"
    offenders = []
    for path in sorted(core.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            if any(n.split(".")[0] in ("bpy", "bpy_extras", "mathutils", "gpu") for n in names):
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert offenders == []
