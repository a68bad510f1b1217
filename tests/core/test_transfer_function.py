# SPDX-License-Identifier: GPL-3.0-or-later
"""Transfer functions: parsing --tf and --tf-range, presets, the LUT, and readable errors."""

from __future__ import annotations

import numpy as np
import pytest

from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.transfer_function import (
    TransferFunction,
    parse_transfer_function,
    parse_value_range,
)

LUT_STEP = 1.0 / 4095  # one LUT cell: the quantisation of the lookup


def opacity_at(tf: TransferFunction, values, value_range=(0.0, 1.0)) -> np.ndarray:
    return tf.opacity(np.asarray(values, dtype=np.float32), value_range)


def test_control_points_interpolate_and_clip():
    tf = parse_transfer_function("0.3:0,0.5:0.6,1:0.9")
    assert tf.points == ((0.3, 0.0), (0.5, 0.6), (1.0, 0.9))
    got = opacity_at(tf, [0.0, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(got, [0.0, 0.0, 0.0, 0.3, 0.6, 0.75, 0.9], atol=2 * 3 * LUT_STEP)
    # Outside the value range: clipped to the ends.
    np.testing.assert_allclose(opacity_at(tf, [-5.0, 7.0]), [0.0, 0.9], atol=1e-6)
    assert got.dtype == np.float32


def test_lut_is_monotone_where_the_points_are():
    lut = parse_transfer_function("0.3:0,0.5:0.6,1:0.9").lut()
    assert lut.shape == (4096,)
    assert np.all(np.diff(lut) >= 0)
    assert lut[0] == 0.0 and lut[-1] == pytest.approx(0.9)
    tent = parse_transfer_function("tent:0.6").lut()
    peak = int(np.argmax(tent))
    assert np.all(np.diff(tent[: peak + 1]) >= 0) and np.all(np.diff(tent[peak:]) <= 0)


def test_points_are_sorted_whatever_order_given():
    a = parse_transfer_function("1:0.9,0.3:0,0.5:0.6")
    b = parse_transfer_function("0.3:0,0.5:0.6,1:0.9")
    np.testing.assert_array_equal(a.lut(), b.lut())


def test_ramp_and_linear():
    values = np.linspace(0, 1, 11)
    for spec in ("ramp", "linear", "RAMP"):
        np.testing.assert_allclose(opacity_at(parse_transfer_function(spec), values), values, atol=LUT_STEP)


def test_tent_preset():
    tf = parse_transfer_function("tent:0.6")
    got = opacity_at(tf, [0.0, 0.4, 0.45, 0.525, 0.6, 0.675, 0.75, 0.9, 1.0])
    np.testing.assert_allclose(got, [0, 0, 0, 0.5, 1, 0.5, 0, 0, 0], atol=10 * LUT_STEP)
    assert opacity_at(tf, [0.6])[0] == pytest.approx(1.0, abs=1e-3)
    # Default centre 0.5.
    assert opacity_at(parse_transfer_function("tent"), [0.5])[0] == pytest.approx(1.0, abs=1e-3)


def test_step_preset():
    tf = parse_transfer_function("step:0.5")
    got = opacity_at(tf, [0.0, 0.3, 0.49, 0.5, 0.51, 0.9, 1.0])
    np.testing.assert_allclose(got, [0, 0, 0, 1, 1, 1, 1], atol=1e-6)


def test_high_preset():
    tf = parse_transfer_function("high")
    np.testing.assert_allclose(opacity_at(tf, [0.0, 0.25, 0.5, 0.75, 1.0]), [0, 0, 0, 0.5, 1], atol=2 * LUT_STEP)
    tf = parse_transfer_function("high:0.8")
    np.testing.assert_allclose(opacity_at(tf, [0.5, 0.8, 0.9, 1.0]), [0, 0, 0.5, 1], atol=3 * LUT_STEP)


def test_opaque_preset():
    np.testing.assert_array_equal(opacity_at(parse_transfer_function("opaque"), [0.0, 0.3, 1.0, 99.0]), 1.0)


def test_value_range_from_the_data_by_default():
    data = np.array([10.0, 15.0, 20.0], dtype=np.float32)
    tf = parse_transfer_function("ramp")
    assert tf.resolved_range(data) == (10.0, 20.0)
    np.testing.assert_allclose(tf.opacity(data), [0.0, 0.5, 1.0], atol=LUT_STEP)


def test_tf_range_maps_values_to_zero_and_one():
    rng = parse_value_range("10,20")
    assert rng == (10.0, 20.0)
    tf = parse_transfer_function("ramp", rng)
    data = np.array([0.0, 10.0, 12.5, 15.0, 20.0, 30.0], dtype=np.float32)
    assert tf.resolved_range(data) == (10.0, 20.0)
    np.testing.assert_allclose(tf.opacity(data), [0.0, 0.0, 0.25, 0.5, 1.0, 1.0], atol=LUT_STEP)
    # An explicit range passed at opacity time wins (the pipeline passes the series' range).
    np.testing.assert_allclose(tf.opacity(data, (0.0, 30.0)), data / 30.0, atol=LUT_STEP)
    assert parse_value_range(None) is None
    assert parse_value_range("-1.5,2e3") == (-1.5, 2000.0)


def test_constant_data_does_not_divide_by_zero():
    data = np.full((3, 3, 3), 4.0, dtype=np.float32)
    with np.errstate(all="raise"):
        opacity = parse_transfer_function("ramp").opacity(data)
    assert np.all(np.isfinite(opacity))


@pytest.mark.parametrize(
    "spec,match",
    [
        ("abc", "VALUE:OPACITY"),
        ("0.5", "VALUE:OPACITY"),
        ("0.5:2", r"outside \[0, 1\]"),
        ("1.5:0.2", r"outside \[0, 1\]"),
        ("1:nan", "finite"),
        ("inf:0.5", "finite"),
        ("", "empty"),
        ("   ", "empty"),
        ("0:0,,1:1", "VALUE:OPACITY"),
        ("0:0;1:1", "VALUE:OPACITY"),
        ("tent:abc", "not a number"),
        ("step:2", r"\[0, 1\]"),
    ],
)
def test_malformed_specs_are_readable_errors(spec, match):
    with pytest.raises(ViewselError, match=match) as info:
        parse_transfer_function(spec)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("--tf") or message.startswith("transfer function")
    assert "Traceback" not in message


@pytest.mark.parametrize("text", ["10", "a,b", "1,2,3", "5,5", "6,5", "nan,1", "0,inf"])
def test_malformed_ranges(text):
    with pytest.raises(ViewselError, match="--tf-range"):
        parse_value_range(text)


def test_bad_value_range_on_the_dataclass():
    with pytest.raises(ViewselError, match="--tf-range"):
        TransferFunction(((0.0, 0.0), (1.0, 1.0)), value_range=(3.0, 3.0))
    with pytest.raises(ViewselError, match="no control points"):
        TransferFunction(())
