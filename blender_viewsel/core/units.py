# SPDX-License-Identifier: GPL-3.0-or-later
"""The length unit of a volume file's spacing, so that the scene shows it at real size in metres.

Scoring does not need it (the measures do not change with scale); the scene does: Blender's unit is the
metre, so a 200 mm brain is 0.2 units across. NRRD says it in ``space units``, NIfTI in its ``xyzt_units``;
a .vdb is in Blender's own units already. A file that gives no unit (.npy, .raw, .tif, NetCDF, a NRRD
without ``space units``) is taken as millimetres, the unit of CT, MRI and most microscopy stacks' spacing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

METRES = {"m": 1.0, "cm": 0.01, "mm": 1e-3, "um": 1e-6, "nm": 1e-9}
SPELLINGS = {"meter": "m", "metre": "m", "micron": "um", "µm": "um", "μm": "um"}
ASSUMED = "mm"
UNIT_CHOICES = ("auto", *METRES)


@dataclass(frozen=True)
class FileUnit:
    """The unit of a file's spacing (a key of ``METRES``) and whether the file said it."""

    unit: str
    stated: bool

    @property
    def metres(self) -> float:
        return METRES[self.unit]

    def note(self, name: str) -> str | None:
        """What to tell the user when the unit was assumed (None when the file said it)."""
        if self.stated:
            return None
        return f"{name} gives no length unit: its spacing is taken as {self.unit} (--unit to say otherwise)"


def _known(text) -> str | None:
    text = str(text).strip().strip('"').lower()
    text = SPELLINGS.get(text.rstrip("s"), SPELLINGS.get(text, text))
    return text if text in METRES else None


def _nrrd_unit(path: Path) -> str | None:
    import nrrd

    with open(path, "rb") as handle:
        units = nrrd.read_header(handle).get("space units")
    found = {_known(u) for u in units or ()}
    return found.pop() if len(found) == 1 else None


def _nifti_unit(path: Path) -> str | None:
    import nibabel

    return _known(nibabel.load(str(path)).header.get_xyzt_units()[0] or "")


def file_unit(path, told: str = "auto") -> FileUnit:
    """The unit of ``path``'s spacing: ``told`` (a key of ``METRES``) unless "auto"; else the file's, or ``ASSUMED``.

    A header that cannot be read here gives the assumed unit: reading it for the volume says what is wrong.
    """
    if told != "auto":
        return FileUnit(told, True)
    path = Path(path)
    name = path.name.lower()
    readers = {".nrrd": _nrrd_unit, ".nhdr": _nrrd_unit, ".nii": _nifti_unit, ".nii.gz": _nifti_unit}
    if name.endswith(".vdb"):
        return FileUnit("m", True)
    reader = next((r for suffix, r in readers.items() if name.endswith(suffix)), None)
    try:
        unit = None if reader is None or not path.is_file() else reader(path)
    except Exception:  # noqa: BLE001 -- any header the readers refuse: the volume's reader says why
        unit = None
    return FileUnit(unit, True) if unit else FileUnit(ASSUMED, False)
