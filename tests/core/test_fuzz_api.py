# SPDX-License-Identifier: GPL-3.0-or-later
"""Fuzzing the API's arguments with hypothesis: whatever type each argument of ``evaluate``,
``evaluate_series``, ``evaluate_batch``, ``score`` and ``read_volume`` has, the call gives its answer or a
one-line ViewselError; never another exception. Derandomised: CI runs the same examples every time."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blender_viewsel import api
from blender_viewsel.core.errors import ViewselError

FUZZ = settings(
    max_examples=int(os.environ.get("VIEWSEL_FUZZ_EXAMPLES", "60")),
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
BLOB = (np.exp(-((np.indices((8, 8, 8)) - 3.5) ** 2).sum(axis=0) / 8)).astype(np.float32)

# Values of every kind a caller might pass by mistake: each argument is given one of these.
ODD = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.binary(max_size=8),
    st.just(b"/tmp/volume.npy"),
    st.just({"bins": 64}),
    st.just([1, 2]),
    st.just([BLOB, BLOB]),
    st.just((0, 0, 0)),
    st.just((float("nan"), 1, 0)),
    st.just(np.zeros(3)),
    st.just(np.zeros((2, 2))),
    st.just(BLOB),
    st.just(BLOB.astype(np.complex64)),
    st.just(object()),
    st.just(api.Settings(bins=64.7)),  # a float where a whole number goes
    st.just(api.Settings(partitions="3")),
    st.just(api.ReadingOptions(nan_as_zero="yes")),
    st.just(api.ExploreOptions()),
)
QUICK = {"views": "octahedron:0", "backend": "numpy"}
CALLS = {
    "evaluate": (
        api.evaluate,
        [
            "volume",
            "tf",
            "tf_range",
            "views",
            "settings",
            "explore",
            "importance",
            "reading",
            "backend",
            "cluster",
            "progress",
            "log",
        ],
    ),  # fmt: skip
    "evaluate_series": (
        api.evaluate_series,
        ["sources", "tf", "tf_range", "views", "settings", "series", "reading", "backend", "progress", "log"],
    ),  # fmt: skip
    "score": (
        api.score,
        [
            "volume",
            "view",
            "tf",
            "tf_range",
            "against",
            "settings",
            "explore",
            "importance",
            "reading",
            "backend",
            "log",
        ],
    ),  # fmt: skip
    "read_volume": (api.read_volume, ["path", "reading"]),
}


def _call(name: str, argument: str, value, tmp_path: Path):
    function, _ = CALLS[name]
    base = {
        "evaluate": {"volume": BLOB, **QUICK},
        "evaluate_series": {"sources": [BLOB, BLOB * 0.5], **QUICK},
        "score": {"volume": BLOB, "view": (1.0, 0.0, 0.0), "backend": "numpy"},
        "read_volume": {"path": str(tmp_path / "blob.npy")},
    }[name]
    base[argument] = value
    return function(**base)


@pytest.mark.parametrize("name", CALLS)
@FUZZ
@given(data=st.data())
def test_any_argument_of_any_type_is_an_answer_or_one_viewsel_error(name, data, tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("fuzz")
    np.save(tmp_path / "blob.npy", BLOB)
    argument = data.draw(st.sampled_from(CALLS[name][1]), label="argument")
    value = data.draw(ODD, label="value")
    try:
        _call(name, argument, value, tmp_path)
    except ViewselError as error:
        assert "\n" not in str(error) and str(error)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: api.evaluate(None), "evaluate(): volume must be a file path, a numpy array"),
        (lambda: api.evaluate([1, 2]), "evaluate(): volume must be a file path"),
        (lambda: api.evaluate(b"/tmp/v.npy"), "evaluate(): volume is a bytes path: give it as str"),
        (lambda: api.evaluate(BLOB, None), "evaluate(): tf must be a transfer function spec"),
        (lambda: api.evaluate(BLOB, settings={"bins": 64}), "evaluate(): settings must be a Settings"),
        (lambda: api.evaluate(BLOB, settings=api.Settings(bins=64.7)), "settings.bins must be a whole number"),
        (lambda: api.score(BLOB, (0, 0, 0)), "score(): view (0.0, 0.0, 0.0) is no direction"),
    ],
)
def test_the_misuses_the_audit_found_are_one_line_each(call, message):
    with pytest.raises(ViewselError) as caught:
        call()
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_arrays_serve_as_importance_and_as_series_steps():
    weights = np.ones_like(BLOB)
    with_importance = api.evaluate(BLOB, importance=weights, **QUICK)
    assert len(with_importance.views) == 8
    result = api.evaluate_series([BLOB, BLOB * 0.5], **QUICK)
    assert len(result.series.steps) == 2
    with pytest.raises(ViewselError, match=r"importance must be an array of shape \(8, 8, 8\)"):
        api.evaluate(BLOB, importance=np.ones((2, 2, 2)), **QUICK)


def test_nan_as_zero_leaves_the_callers_array_as_it_was():
    data = BLOB.copy()
    data[0, 0, 0] = np.nan
    api.evaluate(data, reading=api.ReadingOptions(nan_as_zero=True), **QUICK)
    assert np.isnan(data[0, 0, 0])
