"""Two-view stereo between perspective views of neighbouring panoramas (pure functions).

Depth on the CPU, where COLMAP's PatchMatch needs CUDA: each pair of views is rectified
by the common rotation whose x axis is the baseline (Fusiello's rectification, so it
works whichever way the camera moves: down a shaft or along a pipe), OpenCV's SGBM finds
the disparity, and depth = f · baseline / disparity in the rectified left camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class RectifiedPair:
    """Rectified left/right images, the left one's validity mask, and its camera."""

    left: np.ndarray
    right: np.ndarray
    valid: np.ndarray
    K: np.ndarray  # intrinsics of both rectified cameras
    world_from_rect: np.ndarray  # rotation of both rectified cameras (columns: axes)
    centre: np.ndarray  # left camera centre (world)
    baseline: float


def rectifying_rotation(
    c1: np.ndarray, c2: np.ndarray, axis1: np.ndarray, axis2: np.ndarray
) -> np.ndarray:
    """world_from_rect: x along the baseline c1→c2, z the mean optical axis made
    perpendicular to it, y = z × x (y down as in OpenCV)."""
    x = (c2 - c1) / np.linalg.norm(c2 - c1)
    z = axis1 + axis2
    z = z - (z @ x) * x
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=1)


def baseline_angle_deg(axis: np.ndarray, c1: np.ndarray, c2: np.ndarray) -> float:
    """Angle between a view's optical axis and the baseline (90° is ideal stereo)."""
    b = (c2 - c1) / np.linalg.norm(c2 - c1)
    return float(np.degrees(np.arccos(np.clip(abs(axis @ b), 0, 1))))


def rectify(
    img1: np.ndarray,
    img2: np.ndarray,
    K: np.ndarray,
    world_from_cam1: np.ndarray,
    world_from_cam2: np.ndarray,
) -> RectifiedPair:
    """Rectify two views with the same intrinsics K; poses are 4×4 world_from_cam."""
    r1, r2 = world_from_cam1[:3, :3], world_from_cam2[:3, :3]
    c1, c2 = world_from_cam1[:3, 3], world_from_cam2[:3, 3]
    rect = rectifying_rotation(c1, c2, r1[:, 2], r2[:, 2])
    h, w = img1.shape[:2]
    K_new = np.array([[K[0, 0], 0, w / 2], [0, K[0, 0], h / 2], [0, 0, 1]])
    out = []
    for img, r in ((img1, r1), (img2, r2)):
        rect_from_cam = rect.T @ r
        mx, my = cv2.initUndistortRectifyMap(K, None, rect_from_cam, K_new, (w, h), cv2.CV_32FC1)
        out.append(cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT))
        if len(out) == 1:
            ones = np.full(img.shape[:2], 255, np.uint8)
            valid = cv2.remap(ones, mx, my, cv2.INTER_NEAREST, borderValue=0) > 0
    return RectifiedPair(out[0], out[1], valid, K_new, rect, c1, float(np.linalg.norm(c2 - c1)))


def sgbm_disparity(
    left: np.ndarray, right: np.ndarray, d_min: int, d_max: int, block: int = 5
) -> np.ndarray:
    """Disparity (px, float; NaN where none) of left against right by semi-global
    matching, with the left-right check and speckle filter."""
    n = int(np.ceil(max(16, d_max - d_min) / 16) * 16)
    # OpenCV refuses a search wider than the image leaves room for.
    n = max(16, min(n, (left.shape[1] - d_min - block // 2 - 1) // 16 * 16))
    grey = [cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) if x.ndim == 3 else x for x in (left, right)]
    sgbm = cv2.StereoSGBM_create(
        minDisparity=int(d_min),
        numDisparities=n,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
    )
    disp = sgbm.compute(grey[0], grey[1]).astype(np.float32) / 16.0
    disp[disp < d_min + 0.5] = np.nan  # SGBM marks misses with d_min - 1
    return disp


def local_contrast(image: np.ndarray, window: int) -> np.ndarray:
    """Grey image with its local mean removed and divided by its local deviation: squared
    differences of these ignore the exposure change between two panoramas (auto-exposure),
    which SGBM's Birchfield-Tomasi cost on Sobel-filtered images also ignores."""
    import cv2

    g = (cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image).astype(np.float32)
    mean = cv2.boxFilter(g, -1, (window, window))
    var = cv2.boxFilter(g * g, -1, (window, window)) - mean * mean
    return (g - mean) / np.sqrt(np.maximum(var, 1.0))


def refine_disparity(
    left: np.ndarray, right: np.ndarray, disp: np.ndarray, window: int = 7, rounds: int = 2
) -> np.ndarray:
    """Sub-pixel disparity by a parabola through the windowed squared differences at the
    current disparity and one pixel either side, twice (the second time around the first
    answer, which removes most of the pull toward integers). SGBM's own sub-pixel step
    locks onto integers on slanted surfaces (a pipe wall seen from inside is slanted
    everywhere): on a plane tilted by 6° it was off by 0.25 px, 3 % of the depth."""
    import cv2

    grey = [local_contrast(x, 2 * window + 1) for x in (left, right)]
    h, w = disp.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    found = np.isfinite(disp)
    centre = np.round(np.nan_to_num(disp, nan=0.0)).astype(np.float32)
    for _ in range(rounds):
        cm, c0, cp = (
            cv2.boxFilter(
                (
                    grey[0]
                    - cv2.remap(
                        grey[1],
                        xs - centre - k,
                        ys,
                        cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REFLECT,
                    )
                )
                ** 2,
                -1,
                (window, window),
            )
            for k in (-1.0, 0.0, 1.0)
        )
        curvature = cm - 2 * c0 + cp
        ok = found & (curvature > 1e-6)
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = np.clip(0.5 * (cm - cp) / curvature, -1.0, 1.0)
        centre = np.where(ok, centre + delta, centre).astype(np.float32)
    return np.where(found, centre, np.nan).astype(np.float32)


def depth_from_disparity(disp: np.ndarray, focal: float, baseline: float) -> np.ndarray:
    """z-depth (m) in the rectified left camera; 0 where no disparity."""
    with np.errstate(invalid="ignore", divide="ignore"):
        depth = focal * baseline / disp
    return np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)


def disparity_range(focal: float, baseline: float, z_min: float, z_max: float) -> tuple[int, int]:
    """Disparities that depths between z_min and z_max give."""
    return int(np.floor(focal * baseline / z_max)), int(np.ceil(focal * baseline / z_min))


def pair_depth(
    img1: np.ndarray,
    img2: np.ndarray,
    K: np.ndarray,
    world_from_cam1: np.ndarray,
    world_from_cam2: np.ndarray,
    z_range: tuple[float, float],
    block: int = 5,
    subpixel_rounds: int = 2,
) -> tuple[np.ndarray, np.ndarray, RectifiedPair]:
    """Depth (m, 0 = none) and colour of the rectified left view, and the pair."""
    pair = rectify(img1, img2, K, world_from_cam1, world_from_cam2)
    return rectified_depth(pair, z_range, block, subpixel_rounds), pair.left, pair


def rectified_depth(
    pair: RectifiedPair, z_range: tuple[float, float], block: int = 5, subpixel_rounds: int = 2
) -> np.ndarray:
    """Depth (m, 0 = none) of a rectified pair's left view, within z_range."""
    d_min, d_max = disparity_range(pair.K[0, 0], pair.baseline, *z_range)
    disp = sgbm_disparity(pair.left, pair.right, d_min, d_max, block)
    if subpixel_rounds:
        disp = refine_disparity(pair.left, pair.right, disp, rounds=subpixel_rounds)
    depth = depth_from_disparity(disp, pair.K[0, 0], pair.baseline)
    depth[~pair.valid] = 0
    depth[(depth < z_range[0]) | (depth > z_range[1])] = 0
    return depth


def ring_rotations(baseline: np.ndarray, up: np.ndarray, count: int) -> list[np.ndarray]:
    """world_from_rect of `count` rectified cameras square to the baseline (x along it, as
    rectifying_rotation has it), their optical axes turned about it in equal steps from
    `up` (made square to the baseline): a ring of views at the wall all round a pipe, for
    any direction the probe moves."""
    x = baseline / np.linalg.norm(baseline)
    u = up - (up @ x) * x
    u /= np.linalg.norm(u)
    side = np.cross(x, u)
    out = []
    for k in range(count):
        phi = 2 * np.pi * k / count
        z = np.cos(phi) * u + np.sin(phi) * side
        out.append(np.stack([x, np.cross(z, x), z], axis=1))
    return out


STATIC_WIDTH = 2048  # the widest frame static_pixels and camera_shading look at whole


def small_grey(frames: list[np.ndarray], sigma: float) -> list[np.ndarray]:
    """The frames grey (float32), at most STATIC_WIDTH wide, blurred by sigma px (0: not)."""
    h, w = frames[0].shape[:2]
    step = -(-w // STATIC_WIDTH)
    out = []
    for f in frames:
        g = (cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) if f.ndim == 3 else f).astype(np.float32)
        g = cv2.resize(g, (w // step, h // step), interpolation=cv2.INTER_AREA)
        out.append(cv2.GaussianBlur(g, (0, 0), sigma) if sigma > 0 else g)
    return out


def camera_shading(frames: list[np.ndarray]) -> np.ndarray:
    """The light that rides with a moving camera, as a gain on each pixel (float32, frame
    size, median 1): the median grey of each pixel over the frames. A probe's LEDs light
    the wall in the same pattern in every frame (their fall-off, their highlight on a
    glossy wall); where the wall's own texture is faint, stereo matches that pattern,
    which does not move between panoramas, instead of the wall."""
    h, w = frames[0].shape[:2]
    med = np.median(np.stack(small_grey(frames, 1.0)), axis=0)
    med = cv2.resize(med, (w, h), interpolation=cv2.INTER_LINEAR)
    return (med / max(float(np.median(med)), 1.0)).astype(np.float32)


def flatten_shading(image: np.ndarray, shade: np.ndarray, floor: float = 0.1) -> np.ndarray:
    """An 8-bit image divided by the camera's shading (gains below `floor` held there)."""
    out = image.astype(np.float32) / np.maximum(shade, floor)[..., None]
    return np.clip(out, 0, 255).astype(np.uint8)


def static_pixels(
    frames: list[np.ndarray], ratio: float = 0.2, least_area: float = 0.01
) -> np.ndarray:
    """Pixels of a moving camera's frames that do not change: what rides with the camera
    (a crawler's body, a pole, a rope). The median absolute difference of consecutive
    (blurred, grey) frames is below `ratio` of its median over the image; of those, the
    regions of at least `least_area` of the image are kept, closed and widened by a few
    pixels. A plain wall passing by changes too little as well, but only in patches;
    regions that small are left out. Frames wider than STATIC_WIDTH are looked at
    halved (or less), and the mask is scaled back: 40 frames of 3840 × 1920 would
    otherwise take some 4 GB."""
    h, w = frames[0].shape[:2]
    grey = small_grey(frames, 2.0)
    if len(grey) < 3:
        return np.zeros((h, w), bool)
    change = np.median(np.abs(np.diff(np.stack(grey), axis=0)), axis=0)
    still = (change < ratio * np.median(change)).astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    still = cv2.morphologyEx(still, cv2.MORPH_OPEN, kernel)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(still, connectivity=8)
    big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= least_area * still.size)
    keep = np.isin(labels, big[big > 0]).astype(np.uint8)
    keep = cv2.dilate(cv2.morphologyEx(keep, cv2.MORPH_CLOSE, kernel), kernel, iterations=1)
    return cv2.resize(keep, (w, h), interpolation=cv2.INTER_NEAREST) > 0


def rect_extrinsic(pair: RectifiedPair) -> np.ndarray:
    """4×4 rect_from_world of the rectified left camera."""
    e = np.eye(4)
    e[:3, :3] = pair.world_from_rect.T
    e[:3, 3] = -pair.world_from_rect.T @ pair.centre
    return e
