"""Tests for depthkey.color: known answers, agreement with colour-science, validation."""

from __future__ import annotations

import colour
import numpy as np
import pytest

from depthkey import color
from depthkey.color import (
    COLOR_ENCODINGS,
    DEFAULT_ENCODING,
    decode_to_linear,
    encode_from_linear,
    rgb_to_lab,
    to_lab,
)
from depthkey.errors import ColorEncodingError, ParameterError

REC709 = "ITU-R BT.709"
M_709_TO_XYZ = colour.RGB_COLOURSPACES[REC709].matrix_RGB_to_XYZ

# encoding -> (colour-science colourspace, decoding, encoding) reference functions
_ident = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
REFERENCE = {
    "linear-rec709": (REC709, _ident, _ident),
    "linear-awg3": ("ARRI Wide Gamut 3", _ident, _ident),
    "linear-awg4": ("ARRI Wide Gamut 4", _ident, _ident),
    "arri-logc3": ("ARRI Wide Gamut 3", colour.models.log_decoding_ARRILogC3,
                   colour.models.log_encoding_ARRILogC3),
    "arri-logc4": ("ARRI Wide Gamut 4", colour.models.log_decoding_ARRILogC4,
                   colour.models.log_encoding_ARRILogC4),
    "srgb": (REC709, colour.models.eotf_sRGB, colour.models.eotf_inverse_sRGB),
    "linear-acescg": ("ACEScg", _ident, _ident),
    "acescct": ("ACEScct", colour.models.log_decoding_ACEScct,
                colour.models.log_encoding_ACEScct),
    "linear-aces2065-1": ("ACES2065-1", _ident, _ident),
}

# Code values around every curve's breakpoint, plus the nominal range ends and a little beyond.
BREAK_CODES = np.array([
    -0.05, 0.0, 0.001, 0.04045, 0.0405, 0.0729, 0.092809, 0.149, 0.149658, 0.1497,
    0.155251, 0.1553, 0.18, 0.278396, 0.391007, 0.5, 0.75, 1.0, 1.05,
])
# Scene-linear values around every curve's breakpoint and up to highlights.
BREAK_LINEAR = np.array([
    -0.05, -0.0181, -0.018057, -0.01, 0.0, 0.001, 0.0031308, 0.0032, 0.0078125, 0.0079,
    0.010591, 0.0106, 0.05, 0.18, 0.5, 1.0, 2.0, 10.0, 40.0,
])


def _grey(values):
    """(1, N, 3) float32 plate whose pixels are neutral greys of the given values."""
    v = np.asarray(values, dtype=np.float32)
    return np.repeat(v[None, :, None], 3, axis=2)


def _random_plate(seed, low, high, shape=(7, 9)):
    rng = np.random.default_rng(seed)
    return rng.uniform(low, high, size=shape + (3,)).astype(np.float32)


def _with_breakpoints(plate, values):
    """Append rows whose channels sweep `values` (decorrelated) to a random plate."""
    v = np.asarray(values, dtype=np.float32)
    sweep = np.stack([v, np.roll(v, 3), np.roll(v, 7)], axis=-1)[None]
    pad = np.repeat(sweep[:, :1], plate.shape[1] - sweep.shape[1], axis=1) \
        if sweep.shape[1] < plate.shape[1] else None
    if pad is not None:
        sweep = np.concatenate([sweep, pad], axis=1)
    return np.concatenate([plate, sweep[:, : plate.shape[1]]], axis=0)


# ------------------------------------------------------------------------------------------
# The encoding table
# ------------------------------------------------------------------------------------------


def test_encodings_table():
    required = {"linear-rec709", "linear-awg3", "linear-awg4", "arri-logc3", "arri-logc4",
                "srgb", "linear-acescg", "acescct"}
    assert required <= set(COLOR_ENCODINGS)
    assert DEFAULT_ENCODING == "linear-rec709"
    assert next(iter(COLOR_ENCODINGS)) == DEFAULT_ENCODING
    assert set(REFERENCE) == set(COLOR_ENCODINGS)
    assert all(isinstance(d, str) and d for d in COLOR_ENCODINGS.values())
    with pytest.raises(TypeError):
        COLOR_ENCODINGS["x"] = "y"  # read-only mapping


# ------------------------------------------------------------------------------------------
# Known answers
# ------------------------------------------------------------------------------------------


def test_logc3_mid_grey_decodes_to_018():
    out = decode_to_linear(_grey([0.391007]), "arri-logc3")
    np.testing.assert_allclose(out, 0.18, atol=2e-6)


def test_logc3_mid_grey_encodes_to_0391007():
    out = encode_from_linear(_grey([0.18]), "arri-logc3")
    np.testing.assert_allclose(out, 0.391007, atol=2e-6)


def test_logc4_mid_grey_both_ways():
    np.testing.assert_allclose(colour.models.log_encoding_ARRILogC4(0.18), 0.278396, atol=1e-6)
    np.testing.assert_allclose(encode_from_linear(_grey([0.18]), "arri-logc4"), 0.278396,
                               atol=2e-6)
    np.testing.assert_allclose(decode_to_linear(_grey([0.278396]), "arri-logc4"), 0.18,
                               atol=2e-6)


def test_logc3_logc4_black_and_toe():
    # LogC3 EI 800: linear 0 -> f = 0.092809; LogC4: linear 0 -> code 95/1023 + ... > 0
    np.testing.assert_allclose(encode_from_linear(_grey([0.0]), "arri-logc3"), 0.092809,
                               atol=1e-6)
    np.testing.assert_allclose(decode_to_linear(_grey([0.0]), "arri-logc4"), -0.018057,
                               atol=1e-6)


def test_srgb_half_decodes_to_0214041():
    np.testing.assert_allclose(decode_to_linear(_grey([0.5]), "srgb"), 0.214041, atol=1e-6)
    np.testing.assert_allclose(decode_to_linear(_grey([0.02]), "srgb"), 0.02 / 12.92,
                               atol=1e-7)


def test_acescct_mid_grey():
    # ACEScct(0.18) = (log2(0.18) + 9.72) / 17.52 = 0.4135884...
    code = (np.log2(0.18) + 9.72) / 17.52
    np.testing.assert_allclose(encode_from_linear(_grey([0.18]), "acescct"), code, atol=2e-6)


@pytest.mark.parametrize("encoding", ["linear-awg3", "linear-awg4", "linear-acescg",
                                      "linear-aces2065-1"])
def test_wide_gamut_white_maps_to_rec709_white(encoding):
    out = decode_to_linear(np.ones((2, 3, 3), np.float32), encoding)
    # colour-science's AWG3 matrix is ARRI's published 6-digit one: white within 2e-6
    np.testing.assert_allclose(out, 1.0, atol=2e-6)
    back = encode_from_linear(np.ones((2, 3, 3), np.float32), encoding)
    np.testing.assert_allclose(back, 1.0, atol=2e-6)


def test_awg3_primaries_are_wider_than_rec709():
    # Pure AWG3 red lies outside Rec.709: the green and blue channels go negative.
    out = decode_to_linear(np.array([[[1.0, 0.0, 0.0]]], np.float32), "linear-awg3")
    assert out[0, 0, 0] > 1.0 and out[0, 0, 1] < 0.0 and out[0, 0, 2] < 0.0


# ------------------------------------------------------------------------------------------
# Agreement with colour-science
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", list(REFERENCE))
def test_decode_matches_colour_science(encoding):
    cs, decode_ref, _ = REFERENCE[encoding]
    codes = _with_breakpoints(_random_plate(1, -0.05, 1.05), BREAK_CODES)
    expected = colour.RGB_to_RGB(decode_ref(codes.astype(np.float64)), cs, REC709)
    out = decode_to_linear(codes, encoding)
    assert out.dtype == np.float32 and out.shape == codes.shape
    np.testing.assert_allclose(out, expected, rtol=2e-6, atol=2e-7)


@pytest.mark.parametrize("encoding", list(REFERENCE))
def test_encode_matches_colour_science(encoding):
    cs, _, encode_ref = REFERENCE[encoding]
    linear = _with_breakpoints(_random_plate(2, 0.0, 4.0), BREAK_LINEAR)
    in_space = colour.RGB_to_RGB(linear.astype(np.float64), REC709, cs)
    with np.errstate(invalid="ignore"):  # colour-science evaluates both np.where branches
        expected = encode_ref(in_space)
    out = encode_from_linear(linear, encoding)
    assert out.dtype == np.float32 and out.shape == linear.shape
    atol = 2e-7
    if cs == "ARRI Wide Gamut 3":
        # depthkey inverts the AWG3 -> Rec.709 matrix exactly; colour-science composes ARRI's
        # published 6-digit XYZ -> AWG3 matrix, an inverse only to ~1.2e-6: allow that much
        # of the pixel's brightest channel
        atol = 2e-7 + 1.5e-6 * np.abs(linear).max(axis=-1, keepdims=True)
    assert np.all(np.abs(out - expected) <= 2e-6 * np.abs(expected) + atol)


def test_lab_matches_colour_science_on_random_pixels():
    rng = np.random.default_rng(3)
    rgb = rng.uniform(0.0, 1.0, size=(16, 16, 3)).astype(np.float32)
    rgb[:4] *= 8.0  # scene-linear highlights above white
    rgb[4:6] *= 0.004  # deep shadows: the linear segment of f(t)
    xyz = rgb.astype(np.float64) @ M_709_TO_XYZ.T
    expected = colour.XYZ_to_Lab(xyz)  # D65, CIE 1931 2 degree observer
    out = rgb_to_lab(rgb)
    assert out.dtype == np.float32 and out.shape == rgb.shape
    assert np.abs(out - expected).max() < 1e-3


def test_lab_matches_colour_science_for_out_of_gamut_colours():
    # Saturated AWG3 colours decode to Rec.709 with negative components but non-negative XYZ:
    # no clipping happens, the result still equals colour-science.
    rng = np.random.default_rng(4)
    awg3 = rng.uniform(0.0, 1.0, size=(16, 16, 3)).astype(np.float32)
    awg3[:8, :, 1] *= 0.1
    awg3[8:, :, 2] *= 0.1
    rgb = decode_to_linear(awg3, "linear-awg3")
    xyz = rgb.astype(np.float64) @ M_709_TO_XYZ.T
    real = np.all(xyz >= 0, axis=-1)  # inside the spectral locus side of XYZ
    assert (real & np.any(rgb < 0, axis=-1)).sum() > 20
    expected = colour.XYZ_to_Lab(xyz)
    assert np.abs(rgb_to_lab(rgb)[real] - expected[real]).max() < 1e-3


def test_lab_uses_derived_rec709_matrix_not_rounded_srgb():
    # colour-science's "sRGB" colourspace carries the 4-digit IEC matrix, which puts white at
    # a* = 0.0077; the derived Rec.709 matrix keeps white neutral (see module notes).
    srgb_white = colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ @ np.ones(3)
    assert abs(colour.XYZ_to_Lab(srgb_white)[1]) > 1e-3
    np.testing.assert_allclose(color._lab_matrix() @ np.ones(3), 1.0, atol=1e-12)


# ------------------------------------------------------------------------------------------
# Lab known answers and clipping
# ------------------------------------------------------------------------------------------


def test_lab_of_white_and_grey():
    rgb = np.array([[[1.0, 1.0, 1.0], [0.18, 0.18, 0.18], [4.0, 4.0, 4.0], [0.0, 0.0, 0.0]]],
                   np.float32)
    lab = rgb_to_lab(rgb)
    np.testing.assert_allclose(lab[0, 0], [100.0, 0.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(lab[0, 1], [116.0 * 0.18 ** (1 / 3) - 16.0, 0.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(lab[0, 2], [116.0 * 4.0 ** (1 / 3) - 16.0, 0.0, 0.0], atol=1e-3)
    assert lab[0, 2, 0] > 100.0  # scene-linear values above white give L* > 100
    np.testing.assert_allclose(lab[0, 3], [0.0, 0.0, 0.0], atol=1e-5)


def test_lab_clips_negative_tristimulus_to_zero():
    rgb = np.array([[[-0.5, -0.5, -0.5], [-1e-3, -2e-3, -1e-3]]], np.float32)
    lab = rgb_to_lab(rgb)
    np.testing.assert_allclose(lab, 0.0, atol=1e-5)
    # colour-science would extend the linear segment below zero (L* < 0); depthkey clips
    assert colour.XYZ_to_Lab(M_709_TO_XYZ @ np.full(3, -0.5))[0] < 0


def test_lab_nan_propagates_only_in_its_pixel():
    rgb = np.full((2, 2, 3), 0.5, np.float32)
    rgb[0, 0, 1] = np.nan
    lab = rgb_to_lab(rgb)
    assert np.isnan(lab[0, 0]).any()
    assert np.isfinite(lab.reshape(-1, 3)[1:]).all()


def test_to_lab_is_decode_then_lab():
    codes = _random_plate(5, 0.0, 1.0)
    np.testing.assert_array_equal(to_lab(codes, "arri-logc3"),
                                  rgb_to_lab(decode_to_linear(codes, "arri-logc3")))


# ------------------------------------------------------------------------------------------
# Round trips
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", list(COLOR_ENCODINGS))
def test_round_trip_linear_encode_decode(encoding):
    linear = _with_breakpoints(_random_plate(6, 0.0, 2.0), BREAK_LINEAR)
    linear[:2] *= 20.0  # highlights up to 40x white
    back = decode_to_linear(encode_from_linear(linear, encoding), encoding)
    # within 1e-5 absolute up to white, 1e-5 of the pixel's brightest channel above it
    # (float32 carries ~6e-8 relative, and the gamut matrices mix the channels)
    scale = np.maximum(1.0, np.abs(linear).max(axis=-1, keepdims=True))
    assert np.all(np.abs(back - linear) <= 1e-5 * scale)


@pytest.mark.parametrize("encoding", list(COLOR_ENCODINGS))
def test_round_trip_code_decode_encode(encoding):
    # greys over the whole code range and every breakpoint, plus colours whose channels lie
    # within +-0.15 code of each other. (Pixels mixing code 1.0 with code 0.0 -- linear ~470
    # next to ~0 in LogC4 -- lose ~1e-4 code in the dark channel to float32 rounding of the
    # linear intermediate; that is a property of float32 linear, not of the curves.)
    rng = np.random.default_rng(7)
    base = rng.uniform(-0.05, 1.05, size=(12, 12, 1))
    colours = (base + rng.uniform(-0.15, 0.15, size=(12, 12, 3))).astype(np.float32)
    for codes in (_grey(BREAK_CODES), _grey(np.linspace(-0.05, 1.05, 221)), colours):
        back = encode_from_linear(decode_to_linear(codes, encoding), encoding)
        np.testing.assert_allclose(back, codes, rtol=0, atol=1e-5)


# ------------------------------------------------------------------------------------------
# Input handling
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64])
def test_dtypes_accepted_and_output_float32(dtype):
    codes = _random_plate(8, 0.0, 1.0).astype(dtype)
    reference = decode_to_linear(codes.astype(np.float64), "arri-logc3")
    for fn in (lambda a: decode_to_linear(a, "arri-logc3"),
               lambda a: encode_from_linear(a, "arri-logc4"), rgb_to_lab):
        assert fn(codes).dtype == np.float32
    np.testing.assert_allclose(decode_to_linear(codes, "arri-logc3"), reference,
                               rtol=1e-6, atol=1e-7)


def test_non_contiguous_input():
    codes = _random_plate(9, 0.0, 1.0, shape=(8, 12))
    view = codes[::2, ::3]
    np.testing.assert_array_equal(decode_to_linear(view, "arri-logc3"),
                                  decode_to_linear(np.ascontiguousarray(view), "arri-logc3"))
    np.testing.assert_array_equal(rgb_to_lab(view), rgb_to_lab(np.ascontiguousarray(view)))


@pytest.mark.parametrize("encoding", list(COLOR_ENCODINGS))
def test_inputs_not_modified_and_output_is_new(encoding):
    codes = _random_plate(10, 0.0, 1.0)
    keep = codes.copy()
    out = decode_to_linear(codes, encoding)
    enc = encode_from_linear(codes, encoding)
    lab = rgb_to_lab(codes)
    np.testing.assert_array_equal(codes, keep)
    for result in (out, enc, lab):
        assert not np.shares_memory(result, codes)


def test_read_only_input_is_accepted():
    codes = _random_plate(11, 0.0, 1.0)
    codes.setflags(write=False)
    decode_to_linear(codes, "arri-logc4")
    rgb_to_lab(codes)


def test_non_finite_values_pass_through():
    codes = np.full((2, 2, 3), 0.4, np.float32)
    codes[0, 0, 0] = np.nan
    codes[1, 1, 2] = np.inf
    out = decode_to_linear(codes, "srgb")  # no gamut matrix: channels stay independent
    assert np.isnan(out[0, 0, 0]) and np.isposinf(out[1, 1, 2])
    assert np.isfinite(out[0, 0, 1:]).all() and np.isfinite(out[0, 1]).all()
    out = decode_to_linear(codes, "arri-logc3")  # the matrix spreads NaN within the pixel
    assert not np.isfinite(out[0, 0]).all()
    assert np.isfinite(out[0, 1]).all() and np.isfinite(out[1, 0]).all()


def test_encoding_names_are_case_insensitive():
    codes = _random_plate(12, 0.0, 1.0)
    np.testing.assert_array_equal(decode_to_linear(codes, " ARRI-LogC3 "),
                                  decode_to_linear(codes, "arri-logc3"))


@pytest.mark.parametrize("fn", [decode_to_linear, encode_from_linear, to_lab])
@pytest.mark.parametrize("bad", ["logc3", "rec709", "", None, 3])
def test_unknown_encoding_raises(fn, bad):
    with pytest.raises(ColorEncodingError) as info:
        fn(np.zeros((2, 2, 3), np.float32), bad, where="plate.exr:rgb depthkey:colorEncoding")
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in msg
    assert "plate.exr:rgb depthkey:colorEncoding" in msg
    assert repr(bad) in msg
    for name in COLOR_ENCODINGS:
        assert name in msg


def test_unknown_encoding_default_where():
    with pytest.raises(ColorEncodingError, match=r"^rgb: unknown colour encoding 'nope'"):
        decode_to_linear(np.zeros((1, 1, 3), np.float32), "nope")


@pytest.mark.parametrize("shape", [(4, 5), (4, 5, 4), (4, 5, 1), (3,), (2, 4, 5, 3)])
def test_bad_shapes_raise_parameter_error(shape):
    bad = np.zeros(shape, np.float32)
    for fn, name in ((lambda a: decode_to_linear(a, "arri-logc3"), "rgb"),
                     (lambda a: encode_from_linear(a, "arri-logc3"), "rgb"),
                     (rgb_to_lab, "rgb_linear")):
        with pytest.raises(ParameterError) as info:
            fn(bad)
        msg = str(info.value)
        assert msg.startswith(name + ":") and "(H, W, 3)" in msg and str(shape) in msg


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32, bool, np.complex64])
def test_bad_dtypes_raise_parameter_error(dtype):
    bad = np.zeros((2, 2, 3), dtype)
    with pytest.raises(ParameterError, match=r"^rgb: .*float16, float32 or float64"):
        decode_to_linear(bad, "linear-rec709")
    with pytest.raises(ParameterError, match=r"^rgb_linear: "):
        rgb_to_lab(bad)


def test_lab_vectorised_kernel_matches_reference_kernel():
    # rgb_to_lab's kernel (bit-pattern cube-root estimate + two Halley steps) against the
    # straightforward exp/log kernel, over the whole float32 range, zeros, the linear
    # segment's end, denormals, inf and NaN
    rng = np.random.default_rng(8)
    v = np.concatenate([10.0 ** rng.uniform(-40, 38, 3000), rng.uniform(0, 2, 3000),
                        [0.0, color._LAB_EPSILON, 1e-45, 3.4e38, np.inf, np.nan, -1.0,
                         -np.inf, 0.5]]).astype(np.float32)
    rgb = np.stack([v, np.roll(v, 1), np.roll(v, 2)], -1).reshape(3, -1, 3)
    m = color._lab_matrix()
    ref = np.empty(rgb.shape, np.float32)
    color._lab_kernel(rgb, m, color._LAB_EPSILON, color._LAB_KAPPA, ref)
    out = rgb_to_lab(rgb)
    assert np.array_equal(np.isnan(out), np.isnan(ref))
    assert np.array_equal(np.isposinf(out), np.isposinf(ref))
    assert np.array_equal(np.isneginf(out), np.isneginf(ref))
    fin = np.isfinite(ref)
    assert np.all(np.abs(out[fin] - ref[fin]) <= 1e-6 * np.maximum(1.0, np.abs(ref[fin])))


@pytest.mark.parametrize("encoding", color.LINEAR_ENCODINGS)
def test_chromaticities_table_matches_colour_science(encoding):
    cs = colour.RGB_COLOURSPACES[color._ENCODINGS[encoding].colourspace]
    want = np.concatenate([np.ravel(cs.primaries), np.ravel(cs.whitepoint)])
    np.testing.assert_allclose(color.chromaticities(encoding), want, atol=5e-5)


def test_chromaticities_only_for_linear_encodings():
    assert color.LINEAR_ENCODINGS == ("linear-rec709", "linear-awg3", "linear-awg4", "linear-acescg", "linear-aces2065-1")
    with pytest.raises(ColorEncodingError, match="chromaticities are for the linear encodings"):
        color.chromaticities("arri-logc3")


def test_processing_a_rec709_plate_does_not_import_colour_science(tmp_path):
    """colour-science costs about 0.8 s to import (and warns without matplotlib): a default run
    never needs it."""
    import subprocess
    import sys

    from depthkey import write_plate

    rgb = np.full((36, 64, 3), 0.2, np.float32)
    write_plate(tmp_path / "p.exr", rgb, np.full((9, 16), 2.0, np.float32))
    code = ("import sys, depthkey; depthkey.process_file(sys.argv[1], sys.argv[2], depthkey.ProcessConfig(deep=True)); "
            "print('colour' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "p.exr"), str(tmp_path / "r.exr")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False" and "ColourUsageWarning" not in r.stderr
