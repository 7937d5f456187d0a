"""Dense depth on a synthetic pair with known depth: a textured plane seen by two views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.dense import Conf, partners, stereo_jobs, view_pose
from pipeline.stereo import (
    camera_shading,
    flatten_shading,
    pair_depth,
    rect_extrinsic,
    rectify,
    rectifying_rotation,
    refine_disparity,
    sgbm_disparity,
    static_pixels,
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
    """World points of a rectified depth map, pixel centres at integers as the fusion
    (Open3D) has them."""
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    pts_rect = np.stack(
        [(u - pair.K[0, 2]) / pair.K[0, 0] * z, (v - pair.K[1, 2]) / pair.K[1, 1] * z, z], 1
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


PIPE_R = 0.3  # a textured round pipe along the world x axis


def pipe_panorama(world_from_cam: np.ndarray, width: int = 1024) -> np.ndarray:
    """The equirectangular panorama (COLMAP's EQUIRECTANGULAR) of the inside of the pipe,
    its wall textured by (s, arc length)."""
    v, u = np.mgrid[0 : width // 2, 0:width] + 0.5
    lon, lat = (u / width - 0.5) * 2 * np.pi, (v / (width // 2) - 0.5) * np.pi
    dirs = np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], -1)
    rays = dirs @ world_from_cam[:3, :3].T
    c = world_from_cam[:3, 3]
    # |c_yz + t r_yz| = R, the root ahead of the camera.
    a = (rays[..., 1:] ** 2).sum(-1)
    b = 2 * (rays[..., 1:] * c[1:]).sum(-1)
    t = (-b + np.sqrt(b * b - 4 * a * ((c[1:] ** 2).sum() - PIPE_R**2))) / (2 * a)
    hit = c + t[..., None] * rays
    arc = PIPE_R * np.arctan2(hit[..., 2], hit[..., 1])
    grey = texture(hit[..., 0].astype(np.float32) - 1.0, arc.astype(np.float32) * 1.4)
    return np.repeat(grey[..., None], 3, axis=2)


def test_a_ring_of_views_finds_the_pipe_wall_all_round_and_leaves_out_the_mask():
    import pycolmap

    from pipeline.dense import Conf, ring_pair

    # The panorama camera looks along the pipe (its z = world x), its y down (world -z).
    rot = np.stack([[0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0]], axis=1)
    poses = look(np.zeros(3), rot), look(np.array([0.05, 0.01, 0]), rot)
    pano = pycolmap.Camera(model="EQUIRECTANGULAR", width=1024, height=512, params=[1024, 512])
    images = [pipe_panorama(p) for p in poses]
    still = np.zeros((512, 1024), bool)
    still[340:] = True  # a crawler's body: all below 29.5° under the horizon
    # Sub-pixel refinement, so that SGBM's pull to integers on the slanted wall does not
    # hide an error of the views' geometry.
    conf = Conf(views="ring", ring_views=8, subpixel_rounds=2)
    rings = ring_pair(conf, pano, images, poses, (still, None), (0.1, 1.0))
    found = {k: (depth, pair) for k, depth, pair, _ in rings}
    assert set(found) == set(range(8)) - {4}  # the view straight down is all crawler
    for k, (depth, pair) in found.items():
        assert np.allclose(pair.world_from_rect[:, 0], [0.98058068, 0.19611614, 0])  # baseline
        assert (depth > 0).sum() > 0.5 * pair.valid.sum(), k  # most of what is not mask
        pts = depth_points(depth, pair)
        err = np.hypot(pts[:, 1], pts[:, 2]) - PIPE_R
        assert abs(np.median(err)) < 0.001 and np.percentile(np.abs(err), 90) < 0.01, k
    # Nothing from the crawler's part of the views pitched down beside it.
    for k in (3, 5):
        pts = depth_points(*found[k])
        below = np.degrees(np.arcsin(-pts[:, 2] / np.linalg.norm(pts, axis=1)))
        assert below.max() < 30 and below.max() > 20


def test_static_pixels_are_what_rides_with_the_camera_not_a_plain_patch_of_wall():
    rng = np.random.default_rng(5)
    wall = (rng.random((120, 400)) * 255).astype(np.float32)
    wall[40:52, 100:112] = 128  # a plain patch of wall, 0.6 % of the frame
    body = (rng.random((30, 200)) * 60).astype(np.uint8)  # the crawler, with its own grain
    frames = []
    for k in range(8):  # the wall passes 9 px a frame; the body stays, with sensor noise
        frame = np.roll(wall, 9 * k, axis=1)[:, :200].astype(np.uint8)
        noisy = body.astype(int) + rng.integers(-2, 3, body.shape)
        frame[90:] = np.clip(noisy, 0, 255).astype(np.uint8)
        frames.append(np.repeat(frame[..., None], 3, axis=2))
    still = static_pixels(frames)
    assert still[92:].mean() > 0.99  # the body (its rim widened by a few pixels)
    assert not still[:80].any()  # the wall, its plain patch included


def test_sgbm_searches_no_wider_than_a_narrow_view_allows():
    # A view narrower than the disparities a near wall needs: OpenCV refuses such a search.
    a, b = look(np.zeros(3)), look(np.array([0.1, 0, 0]))
    left, right = render_plane(a)[:, :100], render_plane(b)[:, :100]
    disp = sgbm_disparity(left, right, 2, 400)
    assert disp.shape == left.shape[:2]


def test_static_pixels_of_wide_frames_are_found_at_half_size_and_scaled_back():
    rng = np.random.default_rng(6)
    wall = (rng.random((60, 300)) * 255).astype(np.uint8)
    frames = []
    for k in range(6):  # a 2400-wide panorama: the wall passes, the body below stays
        frame = np.roll(wall, 5 * k, axis=1)[:, :200]
        frame[45:] = 20 + rng.integers(0, 3, (15, 200))
        big = cv2.resize(frame, (2400, 720), interpolation=cv2.INTER_NEAREST)
        frames.append(np.repeat(big[..., None], 3, axis=2))
    still = static_pixels(frames)
    assert still.shape == (720, 2400)
    assert still[560:].mean() > 0.99 and not still[:500].any()


def test_flattening_the_light_that_rides_with_the_camera_lets_stereo_find_a_faint_wall():
    # A faint wall (±19 levels) under a camera-fixed light pattern (gain 0.5-1.5, as a
    # probe's LEDs and their highlight give): SGBM matches the pattern, which does not
    # move, and piles up at the nearest disparity allowed; divided by the median of 12
    # frames of the moving camera, the wall is found.
    rng = np.random.default_rng(7)
    pattern = cv2.GaussianBlur(rng.random((SIZE, SIZE)).astype(np.float32), (0, 0), 1.5)
    gain = 0.5 + (pattern - pattern.min()) / np.ptp(pattern)

    def seen(pose):
        faint = 100 + 0.15 * (render_plane(pose).astype(np.float32) - 128)
        return np.clip(faint * gain[..., None], 0, 255).astype(np.uint8)

    poses = [look(np.array([0.05 * k, 0, 0])) for k in range(12)]
    frames = [seen(p) for p in poses]
    shade = camera_shading(frames)
    assert np.corrcoef(shade.ravel(), gain.ravel())[0, 1] > 0.95
    good = {}
    for name, pair_images in (
        ("raw", (frames[0], frames[4])),
        ("flat", (flatten_shading(frames[0], shade), flatten_shading(frames[4], shade))),
    ):
        depth, _, pair = pair_depth(*pair_images, K, poses[0], poses[4], (0.5, 2.0), 5, 0)
        err = np.abs(depth_points(depth, pair)[:, 2] - PLANE_Z)
        good[name] = (err < 0.02).sum() / depth.size  # within 2 % of the depth
    assert good["flat"] > 0.5 and good["flat"] > 4 * good["raw"], good


def test_ring_views_are_matched_flattened_and_keep_the_colour_as_seen():
    import pycolmap

    from pipeline.dense import Conf, ring_pair

    rot = np.stack([[0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0]], axis=1)
    poses = look(np.zeros(3), rot), look(np.array([0.05, 0.01, 0]), rot)
    pano = pycolmap.Camera(model="EQUIRECTANGULAR", width=512, height=256, params=[512, 256])
    images = [pipe_panorama(p, 512) for p in poses]
    still = np.zeros((256, 512), bool)
    shade = np.full((256, 512), 2.0, np.float32)  # twice the median light everywhere
    conf = Conf(views="ring", ring_views=2)
    plain = list(ring_pair(conf, pano, images, poses, (still, None), (0.1, 1.0)))
    flat = list(ring_pair(conf, pano, images, poses, (still, shade), (0.1, 1.0)))
    assert [r[0] for r in flat] == [r[0] for r in plain] == [0, 1]
    for (_, _, seen, colour), (_, _, matched, kept) in zip(plain, flat, strict=True):
        assert np.array_equal(kept, colour)  # the colour written out is as seen
        assert abs(matched.left.mean() - seen.left.mean() / 2) < 1.0  # matched flattened


def test_flattening_is_refused_for_the_reprojected_views_it_would_not_touch():
    from pydantic import ValidationError

    from pipeline.dense import Conf

    with pytest.raises(ValidationError, match="flatten: only the ring views"):
        Conf(views="reprojected", flatten=True)
    assert Conf(views="ring", flatten=True).flatten


def test_ring_views_of_a_panorama_wider_than_the_cap_are_cut_from_it_shrunk(tmp_path):
    import pycolmap

    from formats.images import write_png
    from pipeline.dense import shrunk_reader

    rng = np.random.default_rng(5)
    image = rng.integers(0, 256, (256, 512, 3), dtype=np.uint8)
    write_png(tmp_path / "p.png", image)
    pano = pycolmap.Camera(model="EQUIRECTANGULAR", width=512, height=256, params=[])
    same, read = shrunk_reader(pano, None)
    assert same is pano and np.array_equal(read(tmp_path / "p.png"), image)
    assert shrunk_reader(pano, 1024)[0] is pano  # narrower than the cap: as it is
    small, read = shrunk_reader(pano, 256)
    assert (small.width, small.height) == (256, 128)
    shrunk = read(tmp_path / "p.png")
    # Each pixel is the mean of the 2 × 2 it replaces.
    blocks = image.reshape(128, 2, 256, 2, 3).astype(float).mean((1, 3))
    assert shrunk.shape == (128, 256, 3) and np.abs(shrunk - blocks).max() <= 1
