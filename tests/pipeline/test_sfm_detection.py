"""The SfM stage's detection copies (pipeline.sfm.detection_image): smoothed against
noise, then given local contrast, and the frames themselves left alone; OpenCV's SIFT
stored as COLMAP stores its own."""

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


def test_opencv_sift_is_stored_as_colmap_stores_sift():
    import cv2

    from pipeline.sfm import opencv_sift

    rng = np.random.default_rng(5)
    wall = cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)).astype(np.float32), (0, 0), 2.0)
    grey = cv2.normalize(wall, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    kp, desc = opencv_sift(grey, 500, 0.03)
    assert 50 < len(kp) <= 500 + 50 and kp.dtype == np.float32 and kp.shape[1] == 4
    assert desc.dtype == np.uint8 and desc.shape == (len(kp), 128)
    # RootSIFT: the bytes / 512 are the square roots of an L1-normalised descriptor.
    assert np.allclose((desc.astype(float) / 512) ** 2 @ np.ones(128), 1.0, atol=0.02)
    # COLMAP's pixel centres are at +0.5: a keypoint of OpenCV's at (x, y) is (x+.5, y+.5).
    ref = cv2.SIFT_create(nfeatures=500, contrastThreshold=0.03).detect(grey, None)
    assert np.allclose(kp[:, :2], np.array([k.pt for k in ref]) + 0.5)
    assert opencv_sift(np.zeros((64, 64), np.uint8), 100, 0.03)[0].shape == (0, 4)


def test_the_bundle_adjustment_fields_reach_the_incremental_mapper(monkeypatch, tmp_path):
    """Plumbing only: pycolmap's mapper is replaced by one that records its options."""
    import pycolmap

    from pipeline import sfm

    seen = {}

    def record(db, images, models, options, input_path):
        seen["options"] = options
        return {}

    monkeypatch.setattr(sfm.pycolmap, "incremental_mapping", record)
    conf = sfm.confs["sequential-incremental"].model_copy(
        update={"ba_global_refinements": 2, "ba_local_refinements": 1, "ba_global_ratio": 1.3}
    )
    assert sfm._map(conf, tmp_path / "db", tmp_path, tmp_path) == {}
    options = seen["options"]
    assert isinstance(options, pycolmap.IncrementalPipelineOptions)
    assert (options.ba_global_max_refinements, options.ba_local_max_refinements) == (2, 1)
    assert options.ba_global_frames_ratio == options.ba_global_points_ratio == 1.3
    default = sfm.confs["sequential-incremental"]
    assert (default.ba_global_refinements, default.ba_local_refinements) == (5, 2)  # COLMAP's


def test_features_found_on_resized_copies_land_where_they_are_in_the_frame(tmp_path):
    """Blobs at known places (pixel centres at +0.5, as COLMAP has them) found by COLMAP's
    SIFT and by OpenCV's (`opencv_sift`, which stores a scale instead of an affine shape)
    on detection copies at 0.75 and 1.5 of the frame, moved back by unscale_features: at
    the blobs, with the blobs' size, and the database's camera is the frame's."""
    import pycolmap

    from formats.images import write_png
    from pipeline.sfm import _extract, confs, prepare_detection, unscale_features

    rng = np.random.default_rng(4)
    width, height = 320, 240
    centres = np.stack([rng.uniform(30, width - 30, 40), rng.uniform(30, height - 30, 40)], 1)
    centres = centres[
        np.min(np.linalg.norm(centres[:, None] - centres[None], axis=2) + 1e3 * np.eye(40), 1) > 25
    ]
    y, x = np.mgrid[:height, :width] + 0.5
    grey = np.zeros((height, width))
    for cx, cy in centres:
        grey += 200 * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * 4.0**2))
    frame = np.repeat(np.clip(grey + 20, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    images = tmp_path / "images"
    images.mkdir()
    write_png(images / "000000.png", frame)
    camera = pycolmap.Camera(
        model="SIMPLE_RADIAL", width=width, height=height, params=[200, 160, 120, 0]
    )
    sizes = {}
    for extractor, scale in [(e, s) for e in ("colmap", "opencv") for s in (0.75, 1.5)]:
        conf = confs["sequential-incremental"].model_copy(
            update={
                "extractor": extractor,
                "threads": 1,
                "detect_scale": scale,
                "denoise_sigma_px": 0.0,
                "contrast_clip": 0.0,
            }
        )
        db = tmp_path / f"{extractor}-{scale}.db"
        prepare_detection(conf, images, tmp_path / f"detect-{extractor}-{scale}", [])
        _extract(conf, db, tmp_path / f"detect-{extractor}-{scale}", camera, [])
        unscale_features(db, camera, scale)
        database = pycolmap.Database.open(db)
        (cam,) = database.read_all_cameras()
        assert (cam.width, cam.height) == (width, height)
        (im,) = database.read_all_images()
        keypoints = database.read_keypoints(im.image_id)
        database.close()
        # every blob found, at its centre. OpenCV's doubled octave puts its keypoints a
        # quarter of a copy's pixel down and right of COLMAP's (0.24 px on the frame
        # itself), so its tolerance is wider.
        near = 0.3 if extractor == "colmap" else 0.6
        off = np.linalg.norm(keypoints[:, None, :2] - centres[None], axis=2)
        nearest = off.min(0)
        assert (nearest < near).mean() > 0.9, (extractor, scale, np.round(nearest, 2))
        at_blob = keypoints[off.argmin(0)[nearest < near]]
        if keypoints.shape[1] == 6:
            size = np.sqrt(np.abs(at_blob[:, 2] * at_blob[:, 5] - at_blob[:, 3] * at_blob[:, 4]))
        else:
            size = at_blob[:, 2]
        sizes[extractor, scale] = np.median(size)
    # the same blobs are the same size in the frame whatever copy found them
    for extractor in ("colmap", "opencv"):
        assert abs(sizes[extractor, 0.75] / sizes[extractor, 1.5] - 1) < 0.25, sizes
