"""Unwrapping a synthetic frame made from a known atlas through a known pose gives the atlas."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pycolmap
import pytest

from pipeline.pipe_model import PipeModel
from pipeline.strips import image_weight, strip_rows, unwrap_frame, unwrap_maps, with_weight

R = 0.0075
PX = 10_000.0  # 10 px/mm
LENGTH = 0.12


def straight_pipe() -> PipeModel:
    return PipeModel.straight(LENGTH, R, 0.001)


def atlas_texture(rows: int, cols: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    noise = rng.random((rows, cols + 40)).astype(np.float32)
    tex = cv2.GaussianBlur(noise, (0, 0), 2.5)[:, 20:-20]
    tex = (tex - tex.min()) / np.ptp(tex)
    rgb = np.stack([tex, 1 - tex, 0.5 * tex + 0.25], -1)
    return (rgb * 255).astype(np.uint8)


def render_frame(camera: pycolmap.Camera, world_from_cam: np.ndarray, atlas: np.ndarray):
    """The frame a camera inside the textured cylinder sees (analytic ray casting)."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width] + 0.5
    rays = camera.cam_ray_from_img(np.stack([u.ravel(), v.ravel()], 1))
    d = rays @ world_from_cam[:3, :3].T
    o = world_from_cam[:3, 3]
    # |o_yz + t d_yz| = R
    a = d[:, 1] ** 2 + d[:, 2] ** 2
    b = 2 * (o[1] * d[:, 1] + o[2] * d[:, 2])
    c = o[1] ** 2 + o[2] ** 2 - R**2
    t = (-b + np.sqrt(np.maximum(b * b - 4 * a * c, 0))) / (2 * np.maximum(a, 1e-12))
    p = o + t[:, None] * d
    phi = np.mod(np.arctan2(-p[:, 1], p[:, 2]), 2 * math.pi)  # right = tangent × up = -Y
    row = p[:, 0] * PX - 0.5
    col = phi / (2 * math.pi) * atlas.shape[1] - 0.5
    frame = cv2.remap(
        atlas,
        col.reshape(u.shape).astype(np.float32),
        row.reshape(u.shape).astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    return frame


@pytest.mark.parametrize("model_name", ["PINHOLE", "OPENCV_FISHEYE"])
@pytest.mark.parametrize("step", [1, 4])
def test_unwrap_recovers_the_atlas(model_name, step):
    width_px = int(round(2 * math.pi * R * PX))
    atlas = atlas_texture(int(LENGTH * PX), width_px)
    if model_name == "PINHOLE":
        camera = pycolmap.Camera(
            model="PINHOLE", width=480, height=480, params=[160.0, 160.0, 240.0, 240.0]
        )
    else:
        f = 240 / math.radians(60)
        camera = pycolmap.Camera(
            model="OPENCV_FISHEYE",
            width=480,
            height=480,
            params=[f, f, 240.0, 240.0, 0.01, -0.002, 0.0, 0.0],
        )
    # Off the axis by 2 mm toward the bottom, tilted 5° down, looking along +X.
    tilt = math.radians(5)
    z = np.array([math.cos(tilt), 0.0, -math.sin(tilt)])
    y = np.array([math.sin(tilt), 0.0, math.cos(tilt)]) * -1  # image down = world down
    x = np.cross(y, z)
    world_from_cam = np.eye(4)
    world_from_cam[:3, :3] = np.stack([x, y, z], 1)
    world_from_cam[:3, 3] = [0.02, 0.0, -0.002]
    frame = render_frame(camera, world_from_cam, atlas)
    rows = strip_rows(0.02, 0.0, 0.06, PX)
    cam_from_world = np.linalg.inv(world_from_cam)[:3]
    mx, my = unwrap_maps(straight_pipe(), camera, cam_from_world, rows, width_px, PX, step)
    weight = image_weight(camera, None)
    rgba = unwrap_frame(with_weight(frame, weight), mx, my)
    rgb, w = rgba[..., :3], rgba[..., 3] / 255.0
    truth = atlas[rows[0] : rows[1]]
    err = np.abs(rgb.astype(float) - truth.astype(float)).mean(-1)
    # Within 20 mm ahead the frame resolves the 0.1 mm texels: the same texture comes back
    # to interpolation error (further ahead the frame itself blurs the wall).
    near = (w > 0.2) & (np.arange(len(w))[:, None] < 200)
    assert near.sum() > 0.5 * 200 * width_px
    assert np.median(err[near]) < 1.5 and np.percentile(err[near], 95) < 6
    # Weights: 1 at the image centre, 0 outside the image.
    assert weight[240, 240] == pytest.approx(1.0, abs=0.01) and weight.min() == 0.0


def test_strip_rows_span_camera_to_ahead():
    assert strip_rows(0.02, 0.0, 0.1, 10_000) == (200, 1200)
