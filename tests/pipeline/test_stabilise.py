"""003's stabilisation: a known similarity recovered from tracked corners, the jitter of a
path removed and its slow part kept, and the stage on tiny's frames with classic_sfm
undoing the warps (the model is of the original camera) or taking them as they are."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from pipeline.stabilisation import apply_warp, frame_motion, similarity, stabilising_warps


def texture(size=(320, 240), seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0, 255, (size[1], size[0])).astype(np.float32)
    return cv2.GaussianBlur(noise, (0, 0), 2.5).clip(0, 255).astype(np.uint8)


def test_frame_motion_recovers_a_known_similarity():
    prev = texture()
    # Shift, turn and zoom about the image centre, as frame_motion reports them.
    c = np.array([(prev.shape[1] - 1) / 2, (prev.shape[0] - 1) / 2])
    about = similarity(3.2, -1.7, math.radians(0.8), 1.01)
    truth = similarity(*c, 0.0) @ about @ similarity(*-c, 0.0)
    grey = cv2.warpAffine(prev, truth[:2], prev.shape[::-1], flags=cv2.INTER_CUBIC)
    # Corners near the border move out of the image; a centre mask keeps the test clean.
    mask = np.zeros_like(prev)
    mask[30:-30, 30:-30] = 255
    (dx, dy, angle, log_scale), tracks = frame_motion(prev, grey, mask)
    assert tracks > 50
    assert dx == pytest.approx(3.2, abs=0.05) and dy == pytest.approx(-1.7, abs=0.05)
    assert math.degrees(angle) == pytest.approx(0.8, abs=0.02)
    assert math.exp(log_scale) == pytest.approx(1.01, abs=5e-4)


def test_warps_remove_the_jitter_and_keep_the_slow_path():
    n = 120
    k = np.arange(n)
    slow = np.c_[0.5 * k, 8 * np.sin(2 * math.pi * k / n)]  # the camera's wanted path (px)
    jitter = np.c_[3 * np.sin(2 * math.pi * k / 4.3), 2 * np.cos(2 * math.pi * k / 3.1)]
    path = slow + jitter
    motions = np.c_[np.diff(path, axis=0), np.zeros((n - 1, 2))]
    warps = stabilising_warps(motions, radius=6, size=(320, 240))
    # A point fixed in the scene at the origin follows `path` in the frames; stabilised,
    # it follows the smoothed path.
    seen = np.array([apply_warp(path[i : i + 1], warps[i])[0] for i in range(n)])
    inner = slice(10, n - 10)
    residual_jitter = seen[inner] - slow[inner] - (seen[inner] - slow[inner]).mean(0)
    assert np.abs(residual_jitter).max() < 0.25 * np.abs(jitter).max()
    assert (
        np.abs(np.diff(seen[inner], 2, axis=0)).max()
        < 0.2 * np.abs(np.diff(path[inner], 2, axis=0)).max()
    )


def test_the_zoom_is_about_the_image_centre():
    (warp,) = stabilising_warps(np.zeros((0, 4)), radius=3, size=(321, 241), zoom=1.1)
    assert apply_warp(np.array([[160.0, 120.0]]), warp) == pytest.approx(np.array([[160, 120]]))
    assert apply_warp(np.array([[0.0, 120.0]]), warp)[0, 0] == pytest.approx(-16.0)


@pytest.mark.slow
@pytest.mark.parametrize("warps", ["undo", "ignore"])
def test_classic_on_stabilised_frames_of_tiny(tiny_dataset, tmp_path, warps):
    """With the warps undone the model is of the original camera and frames (its points
    reproject as without stabilisation); ignoring them, SfM sees the warped frames."""
    import pycolmap

    from pipeline.runner import reconstruct

    changes = {"stabilise": {"enabled": True}, "classic_sfm": {"stabilised_warps": warps}}
    run = tmp_path / "run"
    result = reconstruct(tiny_dataset, "classic", run, changes)
    assert result.status == "complete", result.reason
    record = json.loads((run / "stabilisation.json").read_text())
    assert record["enabled"] and len(record["warps"]) == len(record["motion"]) + 1
    moved = [np.abs(np.asarray(w) - np.eye(3)).max() for w in record["warps"].values()]
    assert max(moved) > 0.05  # tiny's shake was corrected
    info = json.loads((run / "sfm.json").read_text())
    assert info["stabilised"] == warps and info["registered_fraction"] >= 0.9
    linked = sorted(p.name for p in (run / "sfm" / "images").iterdir())
    frame = linked[len(linked) // 2]
    same_as = {"undo": "frames", "ignore": "stabilised"}[warps]
    assert (run / "sfm" / "images" / frame).samefile(run / same_as / frame)
    model = pycolmap.Reconstruction(str(run / "sfm" / "model"))
    errors = [p.error for p in model.points3D.values()]
    assert np.median(errors) < 1.0
