"""The display transforms of particles.render.tonemap, above all the hue-preserving
``luminance`` one beside the per-channel ``filmic``."""

from __future__ import annotations

import numpy as np
import pytest

from particles.render.auto import EXPOSURE_TARGET
from particles.render.tonemap import LUMA, TONEMAPS, to_display


def hue(rgb: np.ndarray) -> np.ndarray:
    """The hue angle (radians) of RGB triples in the opponent plane."""
    r, g, b = np.moveaxis(np.asarray(rgb, dtype=np.float64), -1, 0)
    return np.arctan2(np.sqrt(3.0) * (g - b), 2.0 * r - g - b)


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * (a - b))))


def test_every_tonemap_has_an_auto_exposure_target():
    assert set(EXPOSURE_TARGET) == set(TONEMAPS) and "luminance" in TONEMAPS


@pytest.mark.parametrize("level", [0.0, 0.01, 0.3, 1.0, 2.0, 5.0, 40.0])
def test_grey_maps_as_filmic_on_each_channel(level):
    grey = np.full((2, 3, 3), level)
    np.testing.assert_allclose(to_display(grey, "luminance"), to_display(grey, "filmic"),
                               rtol=1e-12, atol=1e-12)
    plain = np.full((4, 5), level)  # a grey image, no channel axis
    np.testing.assert_array_equal(to_display(plain, "luminance"), to_display(plain, "filmic"))


@pytest.mark.parametrize("colour", [(1.0, 0.1, 1.0), (1.0, 0.1, 0.8), (4.0, 1.0, 0.2),
                                    (0.1, 0.3, 2.0), (3.0, 0.0, 0.0), (0.2, 1.0, 0.4)])
def test_a_bright_saturated_colour_keeps_its_hue(colour):
    rgb = np.array(colour)[None, None, :] * np.array([1.0, 2.0, 3.0])[:, None, None]
    assert (rgb @ np.asarray(LUMA)).max() < 7  # below where the curve reaches white
    before = hue(rgb)
    kept = to_display(rgb, "luminance")
    assert angle(hue(kept), before).max() < 1e-6
    assert kept.max() > 0.5  # bright, not dimmed away
    if len(set(colour)) == 3 and min(colour) > 0:
        # Per-channel filmic moves such a hue (two equal channels or a lone primary keep
        # theirs and lose saturation instead: see the purple below).
        filmic = to_display(rgb, "filmic")
        assert angle(hue(filmic), before).max() > 0.05


def test_the_display_luminance_is_the_filmic_curve_of_the_luminance():
    rgb = np.array([[[3.0, 0.6, 3.0], [0.2, 0.05, 0.01], [4.0, 1.0, 0.2], [0.0, 0.0, 5.0]]])
    lum = rgb @ np.asarray(LUMA)
    shown = to_display(rgb, "luminance") @ np.asarray(LUMA)
    np.testing.assert_allclose(shown, to_display(lum, "filmic"), rtol=1e-12)


def test_output_is_in_0_1_and_monotonic_in_exposure():
    rng = np.random.default_rng(7)
    colours = rng.uniform(0.0, 1.0, (200, 3)) ** 3  # many saturated ones
    colours[:3] = [(1, 0, 0), (0, 0, 1), (1, 1, 1)]
    exposures = np.geomspace(1e-3, 1e3, 60)
    images = np.stack([to_display(colours[None] * e, "luminance")[0] for e in exposures])
    assert images.min() >= 0.0 and images.max() <= 1.0
    assert (np.diff(images, axis=0) >= -1e-12).all()


def test_non_finite_and_negative_input_stay_in_range():
    odd = np.array([[[np.nan, 1.0, 2.0], [np.inf, 0.0, 0.0], [-1.0, -1.0, -1.0],
                     [0.0, 0.0, 0.0]]])
    out = to_display(odd, "luminance")
    assert np.isfinite(out).all() and out.min() >= 0.0 and out.max() <= 1.0
    assert (out[0, 2] == 0).all() and (out[0, 3] == 0).all()


def test_a_scene_takes_the_luminance_tonemap_and_names_a_wrong_one():
    from particles.errors import SceneError
    from particles.scene.loader import from_dict

    assert from_dict({"render": {"tonemap": "luminance"}}).render.tonemap == "luminance"
    with pytest.raises(SceneError, match=r"render\.tonemap") as caught:
        from_dict({"render": {"tonemap": "agx"}})
    assert "luminance" in str(caught.value)
