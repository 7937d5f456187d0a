"""The SfM stage's detection copies (pipeline.sfm.detection_image): smoothed against
noise, then given local contrast, and the frames themselves left alone."""

from __future__ import annotations

import numpy as np

from pipeline.sfm import detection_image


def pale_noisy_wall(seed: int = 0) -> np.ndarray:
    """A pale wall with faint blotches (±3 grey levels) under per-pixel noise (σ 6)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:128, :128]
    blotches = 3 * np.sin(x / 7.0) * np.cos(y / 9.0)
    grey = 170 + blotches + rng.normal(0, 6, (128, 128))
    return np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def test_neither_step_leaves_the_frame_as_it_was():
    image = pale_noisy_wall()
    np.testing.assert_array_equal(detection_image(image, 0.0, 0.0), image)


def test_smoothing_takes_the_noise_and_contrast_brings_the_blotches_up():
    image = pale_noisy_wall()
    y, x = np.mgrid[:128, :128]
    signal = np.sin(x / 7.0) * np.cos(y / 9.0)

    def blotch_to_noise(img):
        g = img[..., 0].astype(float)
        fit = np.polyfit(signal.ravel(), g.ravel(), 1)
        residual = g - np.polyval(fit, signal)
        return abs(fit[0]) / residual.std(), abs(fit[0])

    raw_ratio, raw_amplitude = blotch_to_noise(image)
    smooth_ratio, _ = blotch_to_noise(detection_image(image, 1.0, 0.0))
    both_ratio, both_amplitude = blotch_to_noise(detection_image(image, 1.0, 2.0))
    assert smooth_ratio > 1.5 * raw_ratio  # the noise is what smoothing takes
    assert both_amplitude > 2 * raw_amplitude  # CLAHE stretches the faint blotches
    assert both_ratio > 1.5 * raw_ratio


def test_the_colour_frame_keeps_its_shape_and_type():
    image = pale_noisy_wall()
    out = detection_image(image, 1.0, 2.0)
    assert out.shape == image.shape and out.dtype == np.uint8
