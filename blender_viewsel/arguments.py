# SPDX-License-Identifier: GPL-3.0-or-later
"""The API's arguments checked by type before any work: a wrong one is a ViewselError in one line.

``check_arguments("evaluate", locals())`` at the top of an API function checks each parameter by its
name (``volume``, ``tf``, ``settings``, ...), and the options objects' fields by the type of their
defaults (``Settings(bins=64.7)``: bins takes a whole number). Values are checked further where they
are used (ranges, files); this catches what would otherwise fail deep inside as a TypeError.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Callable

import numpy as np

from .core.errors import ViewselError
from .core.options import plain


def _kind(value) -> str:
    return type(value).__name__


def _is_path(value) -> bool:
    return isinstance(value, (str, os.PathLike)) and isinstance(os.fspath(value), str)


def _refuse(where: str, name: str, wanted: str, value) -> None:
    if isinstance(value, (bytes, os.PathLike)) and not _is_path(value):
        raise ViewselError(f"{where}: {name} is a bytes path: give it as str (or a pathlib.Path)")
    raise ViewselError(f"{where}: {name} must be {wanted}, not {_kind(value)}")


def _path(where, name, value) -> None:
    if not _is_path(value):
        _refuse(where, name, "a file path (str or pathlib.Path)", value)


def _optional_path(where, name, value) -> None:
    if value is not None:
        _path(where, name, value)


def _volume(where, name, value) -> None:
    from .core.volume import VolumeData

    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise ViewselError(f"{where}: {name} is an array of {value.dtype}: give real numbers")
    elif not (_is_path(value) or isinstance(value, VolumeData)):
        _refuse(where, name, "a file path, a numpy array a[x, y, z] or a VolumeData", value)


def _sources(where, name, value) -> None:
    if isinstance(value, _kind_of(".api", "Sources")()):  # found by api.find_sources
        return
    if isinstance(value, (list, tuple)):
        if not value:
            raise ViewselError(f"{where}: {name} is empty: give the steps (files, arrays or VolumeData)")
        for k, item in enumerate(value):
            _volume(where, f"{name}[{k}]", item)
    else:
        _volume(where, name, value)


def _importance(where, name, value) -> None:
    if value is not None:
        _volume(where, name, value)


def _tf(where, name, value) -> None:
    from .core.transfer_function import TransferFunction

    if not isinstance(value, (str, TransferFunction)):
        _refuse(where, name, "a transfer function spec (str, such as 'ramp') or a TransferFunction", value)


def _optional_tf(where, name, value) -> None:
    if value is not None:
        _tf(where, name, value)


def _max_resolution(where, name, value) -> None:
    if value is None:
        return
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
        _refuse(where, name, "None or a whole number of voxels (the longest axis)", value)
    if value < 2:
        raise ViewselError(f"{where}: {name} must be at least 2 voxels, not {value}")


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _tf_range(where, name, value) -> None:
    if value is None or isinstance(value, str):
        return
    if not (isinstance(value, (tuple, list, np.ndarray)) and len(value) == 2 and all(map(_real, value))):
        _refuse(where, name, "None, 'LO,HI' or two numbers (LO, HI)", value)


def _views(where, name, value) -> None:
    from .core.view_sphere import ViewSphere

    if value is None or isinstance(value, ViewSphere) or _is_path(value):
        return
    if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
        return
    try:
        directions = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        directions = None
    if directions is None or directions.ndim != 2 or directions.shape[1] != 3:
        _refuse(where, name, "None, a view count, a sphere spec, a .npy file or a (V, 3) array of directions", value)


def _direction(where, name, value) -> None:
    from .core.scoring import Aim, Camera

    if isinstance(value, (Camera, Aim)):
        return
    if not (isinstance(value, (tuple, list, np.ndarray)) and len(value) == 3 and all(map(_real, value))):
        _refuse(where, name, "a direction (X, Y, Z), a Camera or an Aim", value)
    if not all(math.isfinite(float(c)) for c in value) or not any(float(c) for c in value):
        raise ViewselError(f"{where}: {name} {tuple(float(c) for c in value)} is no direction: give 3 finite numbers, "
                           "not all 0")  # fmt: skip


def _options(kind: Callable[[], type], optional: bool = False):
    def check(where, name, value) -> None:
        wanted = kind()
        if value is None and optional:
            return
        if not isinstance(value, wanted):
            _refuse(where, name, f"a {wanted.__name__} ({wanted.__name__}(...))", value)
        check_fields(value, f"{where}: {name}")

    return check


def check_fields(options, where: str) -> None:
    """Each field of an options dataclass of the type its default has (a whole number for an int, ...)."""
    for field in dataclasses.fields(options):
        default, value = _typical(field), getattr(options, field.name)
        if default is dataclasses.MISSING or default is None or value is None and field.default is None:
            continue
        if isinstance(default, bool):
            ok, wanted = isinstance(value, (bool, np.bool_)), "True or False"
        elif isinstance(default, int):
            ok = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
            wanted = "a whole number"
        elif isinstance(default, float):
            ok, wanted = _real(value), "a number"
        elif isinstance(default, str):
            ok, wanted = isinstance(value, str), "a str"
        else:
            continue
        if not ok:
            raise ViewselError(f"{where}.{field.name} must be {wanted}, not {plain(value)!r}")


def _typical(field: dataclasses.Field):
    """A value of the field's type: its default, or for an optional field (``int | None = None``) its type's."""
    if field.default is not None:
        return field.default
    kind = str(field.type).split("|")[0].strip()  # NOTE: a string under ``from __future__ import annotations``
    return {"bool": False, "int": 0, "float": 0.0, "str": ""}.get(kind)


def _kind_of(module: str, name: str):
    def find():
        import importlib

        return getattr(importlib.import_module(module, __package__), name)

    return find


def _instance(kind: Callable[[], type], wanted: str, optional: bool = False):
    def check(where, name, value) -> None:
        if not (value is None and optional) and not isinstance(value, (kind(), str, os.PathLike)):
            _refuse(where, name, wanted, value)
        if isinstance(value, (str, os.PathLike)):
            _path(where, name, value)

    return check


def _callable(where, name, value) -> None:
    if value is not None and not callable(value):
        _refuse(where, name, "a function (or None)", value)


def _function(where, name, value) -> None:
    if not callable(value):
        _refuse(where, name, "a function", value)


def _text(where, name, value) -> None:
    if not isinstance(value, str):
        _refuse(where, name, "a str", value)


def _optional_text(where, name, value) -> None:
    if value is not None:
        _text(where, name, value)


def _flag(where, name, value) -> None:
    if not isinstance(value, (bool, np.bool_)):
        _refuse(where, name, "True or False", value)


def _result(where, name, value) -> None:
    from .core.result import Result

    if not isinstance(value, Result):
        _refuse(where, name, "a Result (from evaluate, or Result.read(path))", value)


_SETTINGS = ".core.settings"
_RULES = {
    "volume": _volume,
    "path": _path,
    "sources": _sources,
    "folder": _path,
    "out": _path,
    "tf": _tf,
    "tf_range": _tf_range,
    "views": _views,
    "view": _direction,
    "settings": _options(_kind_of(_SETTINGS, "Settings")),
    "explore": _options(_kind_of(_SETTINGS, "ExploreOptions")),
    "reading": _options(_kind_of(_SETTINGS, "ReadingOptions")),
    "series": _options(_kind_of(_SETTINGS, "SeriesOptions")),
    "stills": _options(_kind_of(_SETTINGS, "StillsOptions")),
    "tour": _options(_kind_of(_SETTINGS, "TourOptions"), optional=True),
    "importance": _importance,
    "backend": _text,
    "cluster": _instance(
        _kind_of(".runs.cluster", "ClusterOptions"),
        "None, 'tcp://HOST:PORT', 'local:N' or a ClusterOptions",
        optional=True,
    ),  # fmt: skip
    "against": _instance(_kind_of(".core.result", "Result"), "None, a Result or its JSON file", optional=True),
    "progress": _callable,
    "log": _function,
    "timings": _flag,
    "result": _result,
    "blend": _optional_path,
    "render": _optional_path,
    "sphere_map": _optional_path,
    "render_tour": _optional_path,
    "look": _optional_text,
    "unit": _text,
    "interpolation": _text,
    "max_resolution": _max_resolution,
}


# Where a function takes a parameter of another kind than the others' of its name.
_OWN_RULES = {"build_scene": {"tf": _optional_tf}}  # None: the transfer function the result was scored with


def check_arguments(where: str, arguments: dict) -> None:
    """Refuse an argument of the wrong type (``arguments``: the API function's ``locals()``) in one line."""
    own = _OWN_RULES.get(where, {})
    for name, value in arguments.items():
        rule = own.get(name, _RULES.get(name))
        if rule is not None:
            rule(f"{where}()", name, value)
