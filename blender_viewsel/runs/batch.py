# SPDX-License-Identifier: GPL-3.0-or-later
"""A batch of volumes (a folder of scans): each scored on its own, one Result per volume and a summary table.

Every volume file of the folder is one volume (numbered siblings are not a series here), read with the
same reading options. Each Result goes to ``OUT/<file name>.json`` as soon as it is done (written whole,
never half a file), and ``OUT/summary.tsv`` lists every volume, with the error of those that failed;
a volume that fails does not stop the others. On one machine the volumes run one after another; on a
Dask cluster (``runs.cluster``) each is one task, evaluated whole on a worker.
"""

from __future__ import annotations

import functools
import os
import stat
from collections.abc import Callable, Generator
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import USER_ERRORS, ViewselError, user_error
from ..core.paths import file_status, os_error, user_path, write_atomically
from ..core.progress import Progress, relay
from ..core.result import Result
from ..core.settings import Settings
from ..core.transfer_function import TransferFunction
from ..core.view_sphere import ViewSphere

SUMMARY = "summary.tsv"
COLUMNS = ("volume", "status", "shape", "views", "best", "entropy", "direction", "representatives", "seconds")


@dataclass
class BatchEntry:
    """One volume of the batch: where its Result went, or why it has none."""

    source: str
    json: str
    result: Result | None = None
    error: str | None = None

    def row(self, timings: bool = True) -> list[str]:
        """Its line of the summary table (``COLUMNS``)."""
        name = Path(self.source).name
        if self.result is None:
            return [name, "error"] + [""] * (len(COLUMNS) - (2 if timings else 3))
        result = self.result
        best = result.views[result.best]
        row = [
            name,
            "ok",
            "x".join(map(str, result.shape)),
            str(len(result.views)),
            str(result.best),
            f"{best.entropy:.4f}",
            ",".join(f"{c:+.3f}" for c in best.direction),
            " ".join(map(str, result.representatives)),
        ]
        return row + [f"{result.timings.get('total', 0.0):.2f}"] if timings else row


def batch_files(folder) -> list[Path]:
    """The volume files of ``folder`` (regular files with a readable extension), in natural order."""
    from ..core import formats
    from ..core.series import natural_key

    folder = user_path(folder)
    status = file_status(folder)
    if status is None or not stat.S_ISDIR(status.st_mode):
        raise ViewselError("not a folder: evaluate-batch scores every volume file of a folder", folder)
    try:
        names = os.listdir(folder)
    except OSError as error:
        raise os_error(error, folder, "cannot list the folder") from None
    files = []
    for name in sorted(names, key=natural_key):
        entry = folder / name
        found = file_status(entry)
        if found is not None and stat.S_ISREG(found.st_mode):
            if formats.volume_extension(entry) in formats.SUPPORTED_EXTENSIONS:
                files.append(entry)
    if not files:
        raise ViewselError(f"no volume files ({', '.join(formats.SUPPORTED_EXTENSIONS)}) in the folder", folder)
    return files


def evaluate_batch(
    files: list[Path],
    out: str,
    tf: TransferFunction,
    sphere: ViewSphere,
    settings: Settings = Settings(),
    reading: dict | None = None,
    backend: str = "auto",
    cluster=None,
    timings: bool = True,
    log: Callable[[str], None] = print,
) -> Generator[Progress, None, list[BatchEntry]]:
    """Score each of ``files`` (``read_volume(file, **reading)``); yields ``Progress``, returns the entries.

    ``cluster``: a ``cluster.Cluster`` to run on (one task per volume), else here one after another.
    """
    from ..core.formats import read_one_volume

    settings.check(sphere.count)
    folder = user_path(out)
    entries = [BatchEntry(str(f), str(folder / f"{f.name}.json")) for f in files]

    def finished(k: int, outcome) -> None:
        if isinstance(outcome, Result):
            outcome = _written(outcome, entries[k].json, timings)
        if isinstance(outcome, Result):
            entries[k].result = outcome
        else:
            entries[k].error = str(user_error(outcome))
            log(f"error: {entries[k].error}")

    readers = [functools.partial(read_one_volume, f, **(reading or {})) for f in files]
    if cluster is None:
        yield from _one_by_one(readers, tf, sphere, settings, backend, finished, log)
    else:
        from . import cluster as on_cluster

        yield from on_cluster.evaluate_each(cluster, readers, tf, sphere, settings, finished, backend)
    write_summary(entries, folder / SUMMARY, timings)
    return entries


def _written(result: Result, path: str, timings: bool) -> Result | ViewselError:
    """``result`` once written to ``path``, or why it could not be: one that cannot be written stops no other."""
    try:
        result.write(path, timings=timings)
    except ViewselError as error:
        return error
    return result


def _one_by_one(readers, tf, sphere, settings, backend_name, finished, log) -> Generator[Progress, None, None]:
    from ..core.pipeline import evaluate
    from ..gpu import select_backend

    backend, reason = select_backend(backend_name, log=log)
    log(f"backend: {reason}")
    count = len(readers)
    for k, read in enumerate(readers):
        name = Path(read.args[0]).name
        try:
            volume = read()
            steps = evaluate(volume, tf, sphere, backend, settings)
            result = yield from relay(steps, lambda p, k=k, name=name: Progress((k + p.fraction) / count, name))
        except USER_ERRORS as error:
            finished(k, error)
        except MemoryError:
            finished(k, ViewselError("out of memory; try --max-resolution with a smaller size", read.args[0]))
        else:
            finished(k, result)


def summary_text(entries: list[BatchEntry], timings: bool = True, separator: str = "\t") -> str:
    """The summary table: a header, then one row per volume (an error's message after the columns)."""
    columns = COLUMNS if timings else COLUMNS[:-1]
    rows = [list(columns) + ["result"]]
    rows += [e.row(timings) + [e.error if e.result is None else Path(e.json).name] for e in entries]
    if separator != "\t":  # aligned for a terminal
        widths = [max(len(row[c]) for row in rows) for c in range(len(columns))]
        return "\n".join(separator.join(v.ljust(w) for v, w in zip(row, widths, strict=False)) for row in rows)
    return "\n".join(separator.join(row) for row in rows)


def write_summary(entries: list[BatchEntry], path: Path, timings: bool = True) -> None:
    text = (summary_text(entries, timings) + "\n").encode("utf-8")
    write_atomically(path, lambda handle: handle.write(text), "the batch summary")
