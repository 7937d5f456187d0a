"""Dense depth on a synthetic pair with known depth: a textured plane seen by two views."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.dense import Conf, partners, stereo_jobs, view_pose
from pipeline.stereo import (
    pair_depth,
    rect_extrinsic,
    rectify,
    rectifying_rotation,
    refine_disparity,
    sgbm_disparity,
)

SIZE = 160
F = 80.0  # 90° views
K = np.array([[F, 0, SIZE / 2], [0, F, SIZE / 2], [0, 0, 1.0]])
PLANE_Z = 1.0  # the plane z = 1 m in the world


def texture(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A seeded random texture on the plane: cells of 15 mm, a little more than a pixel
    at 1 m, so that the views are not aliased."""
    import cv2

    rng = np.random.default_rng(3)
    grid = cv2.GaussianBlur(rng.random((200, 200)).astype(np.float32), (0, 0), 0.7)
    grid = (grid - grid.min()) / np.ptp(grid)
    u = np.clip(((x + 1.5) / 3.0 * 199), 0, 199).astype(np.float32)
    v = np.clip(((y + 1.5) / 3.0 * 199), 0, 199).astype(np.float32)
    val = cv2.remap(grid, u, v, cv2.INTER_LINEAR)
    return np.clip(val * 255, 0, 255).astype(np.uint8)


def look(centre, rot=np.eye(3)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, centre
    return m


def render_plane(world_from_cam: np.ndarray) -> np.ndarray:
    """The view of the textured plane z = PLANE_Z (RGB)."""
    v, u = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    rays = np.stack([(u - K[0, 2]) / F, (v - K[1, 2]) / F, np.ones_like(u)], -1)
    rays = rays @ world_from_cam[:3, :3].T
    c = world_from_cam[:3, 3]
    t = (PLANE_Z - c[2]) / rays[..., 2]
    hit = c + t[..., None] * rays
    grey = texture(hit[..., 0].astype(np.float32), hit[..., 1].astype(np.float32))
    return np.repeat(grey[..., None], 3, axis=2)


def depth_points(depth: np.ndarray, pair) -> np.ndarray:
    """World points of a rectified depth map."""
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    pts_rect = np.stack(
        [
            (u + 0.5 - pair.K[0, 2]) / pair.K[0, 0] * z,
            (v + 0.5 - pair.K[1, 2]) / pair.K[1, 1] * z,
            z,
        ],
        1,
    )
    e = rect_extrinsic(pair)
    return (pts_rect - e[:3, 3]) @ e[:3, :3]


@pytest.mark.parametrize("baseline", [np.array([0.2, 0, 0]), np.array([0, 0.2, 0.0])])
def test_plane_depth_is_recovered_whichever_way_the_camera_moves(baseline):
    # Sideways (x) as along a pipe seen by a side view, or along the image's y as a
    # side view of a camera lowered down a shaft: the rectification handles both.
    tilt = np.array([[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]])
    a, b = look(np.zeros(3), tilt), look(baseline, tilt)
    depth, colour, pair = pair_depth(render_plane(a), render_plane(b), K, a, b, (0.3, 3.0))
    assert pair.baseline == pytest.approx(0.2)  # 16 px of disparity at 1 m
    assert (depth > 0).mean() > 0.4  # much of the view matched
    pts = depth_points(depth, pair)
    err = np.abs(pts[:, 2] - PLANE_Z)
    assert np.median(err) < 0.005 and np.percentile(err, 90) < 0.02  # 0.5 % of the depth
    assert colour.shape == (SIZE, SIZE, 3)


def test_subpixel_refinement_removes_sgbms_pull_to_integers_on_a_slanted_plane():
    th = 0.1
    tilt = np.array([[1, 0, 0], [0, np.cos(th), -np.sin(th)], [0, np.sin(th), np.cos(th)]])
    a, b = look(np.zeros(3), tilt), look(np.array([0.1, 0, 0]), tilt)
    pair = rectify(render_plane(a), render_plane(b), K, a, b)
    v = np.arange(SIZE) + 0.5
    z = 1.0 / (np.sin(th) * (v - K[1, 2]) / F + np.cos(th))  # camera depth of each row
    truth = (F * 0.1 / z)[:, None]
    raw = sgbm_disparity(pair.left, pair.right, 0, 32)
    refined = refine_disparity(pair.left, pair.right, raw)
    raw_err = np.nanmedian(np.abs(raw - truth))
    refined_err = np.nanmedian(np.abs(refined - truth))
    assert refined_err < 0.5 * raw_err and refined_err < 0.06


def test_rectified_axes_put_the_baseline_on_x():
    c1, c2 = np.zeros(3), np.array([0.0, 0.2, 0.0])
    rot = rectifying_rotation(c1, c2, np.array([0, 0, 1.0]), np.array([0, 0.1, 1.0]))
    assert np.allclose(rot.T @ rot, np.eye(3)) and np.isclose(np.linalg.det(rot), 1)
    assert np.allclose(rot[:, 0], [0, 1, 0])  # x along the baseline
    assert rot[:, 2] @ [0, 0, 1] > 0.99  # looking where the cameras look


def test_stereo_jobs_take_the_views_across_the_baseline():
    # A camera lowered down a shaft (world -z), its panorama frame's y (down) along -z.
    down = np.array([[1, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # world_from_pano: y → -z
    poses = {f"{k:06d}.png": look(np.array([0, 0, -0.05 * k]), down) for k in range(5)}
    assert partners(poses, 0.08, 0.25) == [
        ("000000.png", "000002.png"),
        ("000001.png", "000003.png"),
        ("000002.png", "000004.png"),
    ]
    views = {
        "front": {"cam_from_rig_rotation": np.eye(3).tolist()},
        "down": {"cam_from_rig_rotation": [[1, 0, 0], [0, 0, -1], [0, 1, 0]]},  # z → pano y
    }
    assert view_pose(poses["000000.png"], views["down"]["cam_from_rig_rotation"])[:3, 2] @ [
        0,
        0,
        -1,
    ] == pytest.approx(1)
    conf = Conf(baseline_sizes=0.08, max_baseline_sizes=0.25, min_angle_deg=60.0)
    jobs = stereo_jobs(poses, views, conf, 1.0)
    assert {v for _, _, v in jobs} == {"front"}  # the down view looks along the motion
    assert len(jobs) == 3
