"""The 8-bit depth map without Blender: encoding, decoding, the error bounds, the automatic
range, misses, and the greys that survive the view transform (engine/tracer/depth.py); the
'DEPTH' output of the pure tracer traces camera rays only."""

import numpy as np
import pytest

from engine.tracer import depth
from engine.tracer.depth import (
    BACKGROUND_DEPTH,
    auto_depth_range,
    decode_depth,
    encode_depth,
    error_bound,
    sup_error_bound,
)

RANGES = [(1.0, 1000.0), (0.1, 100.0), (6.58, 21.25), (2.0, 2.5)]
# Float64 decoding of float32 depths: a tolerance far below any bound here.
SLACK = 1e-9


def depths(near, far, n=200001):
    """Dense depths over [near, far], uniform in z and in 1/z, both ends included."""
    z = np.concatenate([np.linspace(near, far, n), 1.0 / np.linspace(1 / near, 1 / far, n)])
    return z.astype(np.float32).astype(np.float64).clip(near, far)


@pytest.mark.parametrize("near, far", RANGES)
@pytest.mark.parametrize("encoding", depth.ENCODINGS)
@pytest.mark.parametrize("invert", [False, True])
def test_round_trip_within_the_bound_at_every_depth(near, far, encoding, invert):
    z = depths(near, far)
    levels = encode_depth(z, near, far, encoding, invert)
    assert levels.dtype == np.uint8
    decoded = decode_depth(levels, near, far, encoding, invert)
    error = np.abs(decoded - z)
    bound = error_bound(z, near, far, encoding)
    assert np.all(error <= bound * (1 + SLACK) + SLACK * far)
    # The bound is tight: some depth comes within 1 % of it (the dense sampling finds one).
    assert (error / np.maximum(bound, 1e-300)).max() > 0.99
    sup_abs, sup_rel = sup_error_bound(near, far, encoding)
    assert error.max() <= sup_abs * (1 + SLACK)
    assert (error / z).max() <= sup_rel * (1 + SLACK)


@pytest.mark.parametrize("near, far", RANGES)
def test_bounds_are_the_half_step_formulas(near, far):
    h = (far - near) / 255 / 2
    assert error_bound(np.array([near, (near + far) / 2]), near, far, "LINEAR")[1] == \
        pytest.approx(h)
    assert sup_error_bound(near, far, "LINEAR") == pytest.approx((h, h / near))
    d = (1 / near - 1 / far) / 255 / 2
    z = np.array([near, np.sqrt(near * far)])
    # Away from far, z^2 d / (1 - z d): the z^2 growth of the inverse encoding.
    np.testing.assert_allclose(error_bound(z, near, far, "INVERSE"),
                               np.minimum(z * z * d / (1 - z * d), far - z), rtol=1e-12)
    # The worst relative error of both encodings is (far / near - 1) / 510: at near for
    # LINEAR, close to far for INVERSE.
    assert sup_error_bound(near, far, "INVERSE")[1] == pytest.approx(
        (far / near - 1) / 510, rel=1e-3)


def test_levels_near_white_far_black_and_inverted():
    near, far = 2.0, 10.0
    for encoding in depth.ENCODINGS:
        assert encode_depth([near, far], near, far, encoding).tolist() == [255, 0]
        assert encode_depth([near, far], near, far, encoding, invert=True).tolist() == [0, 255]
        assert decode_depth([255, 0], near, far, encoding).tolist() == [near, far]
        assert decode_depth([0, 255], near, far, encoding, invert=True).tolist() == [near, far]
    assert encode_depth(6.0, near, far, "LINEAR") == 128  # 127.5 rounds to even
    assert encode_depth(1 / (0.5 * (1 / near + 1 / far)), near, far, "INVERSE") in (127, 128)
    # Monotonic: nearer is never darker.
    z = np.linspace(near, far, 1000)
    for encoding in depth.ENCODINGS:
        assert np.all(np.diff(encode_depth(z, near, far, encoding).astype(int)) <= 0)


def test_misses_and_out_of_range_depths():
    near, far = 1.0, 50.0
    z = np.array([np.inf, np.nan, BACKGROUND_DEPTH, 1e12, 80.0, 0.5, -1.0], np.float32)
    for encoding in depth.ENCODINGS:
        levels = encode_depth(z, near, far, encoding)
        # Misses (inf, NaN, Blender's 1e10) and depths beyond far are far (black); depths
        # nearer than near are near (white).
        assert levels.tolist() == [0, 0, 0, 0, 0, 255, 255]
        assert encode_depth(z, near, far, encoding, invert=True).tolist() == \
            [255, 255, 255, 255, 255, 0, 0]
        assert np.isfinite(decode_depth(levels, near, far, encoding)).all()


def test_auto_range_is_the_visible_geometry():
    z = np.array([np.inf, 3.5, BACKGROUND_DEPTH, 12.25, 7.0, np.nan], np.float32)
    assert auto_depth_range(z) == (3.5, 12.25)
    assert auto_depth_range(np.full(10, np.inf, np.float32)) is None
    assert auto_depth_range(np.array([], np.float32)) is None


def test_zero_width_range_and_bad_ranges():
    # One plane facing the camera: near == far. Geometry is white, misses black.
    levels = encode_depth([4.0, np.inf], 4.0, 4.0, "LINEAR")
    assert levels.tolist() == [255, 0]
    assert decode_depth(levels, 4.0, 4.0, "LINEAR").tolist() == [4.0, 4.0]
    assert sup_error_bound(4.0, 4.0, "INVERSE") == (0.0, 0.0)
    with pytest.raises(ValueError, match="far"):
        encode_depth([1.0], 10.0, 5.0, "LINEAR")
    with pytest.raises(ValueError, match="greater than 0"):
        encode_depth([1.0], 0.0, 5.0, "INVERSE")
    with pytest.raises(ValueError, match="encoding"):
        encode_depth([1.0], 1.0, 5.0, "LOG")


@pytest.mark.parametrize("transfer, encode", [
    (depth.SRGB, lambda v: np.where(v <= 0.0031308, 12.92 * v,
                                    1.055 * np.power(v, 1 / 2.4) - 0.055)),
    (depth.GAMMA_24, lambda v: np.power(v, 1 / 2.4)),
    (depth.IDENTITY, lambda v: v),
])
def test_scene_linear_greys_come_back_as_their_levels(transfer, encode):
    """The grey written for a level, through the display's encoding in float32, lands within
    1e-4 of a level's centre: far inside the +-0.5 / 255 an 8-bit rounding allows."""
    levels = np.arange(256)
    linear = depth.levels_to_scene_linear(levels, transfer)
    assert linear.dtype == np.float32 and linear[0] == 0.0 and linear[-1] == 1.0
    display = encode(linear.astype(np.float64)) * 255
    assert np.abs(display - levels).max() < 1e-3
    assert (np.rint(display) == levels).all()


def test_colour_management_problems_name_the_setting():
    assert depth.exact_output_problems("Standard", "sRGB") == []
    assert depth.exact_output_problems("Raw", "Rec.1886") == []
    assert depth.display_transfer("Standard", "Display P3") == depth.SRGB
    assert depth.display_transfer("Standard", "Rec.2020") == depth.GAMMA_24
    assert depth.display_transfer("AgX", "sRGB") is None
    assert depth.display_transfer("Standard", "Rec.2100-PQ") is None
    problems = depth.exact_output_problems("AgX", "sRGB", look="AgX - Punchy", exposure=1.0,
                                           gamma=1.0, use_curve_mapping=True, dither=1.0)
    sentences = " | ".join(sentence for _, sentence in problems)
    for setting in ("View Transform to Standard", "Look to None", "Exposure", "curves",
                    "Dither to 0"):
        assert setting in sentences
    assert len(problems) == 5


def test_encoder_auto_range_widens_with_each_band_and_is_exact_at_the_end():
    from engine.tracer.scene import Settings

    settings = Settings(output="DEPTH", depth_encoding="INVERSE", depth_invert=True)
    encoder = depth.DepthMapEncoder(settings, depth.SRGB)
    band1 = np.array([5.0, 6.0, np.inf], np.float32)
    band2 = np.array([2.0, 9.0], np.float32)
    encoder.observe(band1)
    assert encoder.range == (5.0, 6.0)
    encoder.observe(np.full(4, np.inf, np.float32))
    encoder.observe(band2)
    assert encoder.range == (2.0, 9.0)
    rgba = encoder.rgba(band1)
    assert rgba.dtype == np.float32 and rgba.shape == (3, 4)
    np.testing.assert_array_equal(rgba[:, 3], 1.0)
    np.testing.assert_array_equal(rgba[:, 0], rgba[:, 1])
    expected = encode_depth(band1, 2.0, 9.0, "INVERSE", invert=True)
    np.testing.assert_array_equal(encoder.levels(band1), expected)
    assert expected[-1] == 255  # inverted: a miss is white
    # film_transparent: a miss is transparent black (premultiplied).
    transparent = encoder.rgba(band1, alpha=np.array([1, 1, 0], np.float32))
    assert transparent[2].tolist() == [0.0, 0.0, 0.0, 0.0]
    fixed = depth.DepthMapEncoder(Settings(depth_auto=False, depth_near=1.0, depth_far=3.0))
    fixed.observe(band2)
    assert fixed.range == (1.0, 3.0)
    with pytest.raises(ValueError):
        depth.DepthMapEncoder(Settings(depth_auto=False, depth_near=3.0, depth_far=1.0))


@pytest.mark.parametrize("builder", ["boxes_point_lights", "glass_sphere", "prism_and_mirror"])
def test_depth_output_traces_camera_rays_only_in_the_pure_tracer(builder):
    """The same scene with 'COLOR' traces shadow (and reflection, refraction) rays; with
    'DEPTH' only the camera rays, and the film's depth is the same."""
    from dataclasses import replace

    from engine.tracer.bands import render_scene
    from tests.support import scenes_pure

    scene = getattr(scenes_pure, builder)()
    colour = render_scene(scene)
    scene.settings = replace(scene.settings, output="DEPTH")
    depth_only = render_scene(scene)
    pixels = scene.camera.width * scene.camera.height
    kinds = set(colour.accel.stats.rays) - {"camera", "sphere proxy"}
    assert kinds, "the colour render should trace more than camera rays"
    # 'sphere proxy' is the broad phase of the same camera rays against analytic spheres.
    assert set(depth_only.accel.stats.rays) <= {"camera", "sphere proxy"}
    assert depth_only.accel.stats.rays["camera"] == pixels
    np.testing.assert_array_equal(depth_only.film.depth, colour.film.depth)
    z = depth_only.film.depth
    assert not np.isnan(z).any() and np.isfinite(z).any()
