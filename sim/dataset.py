"""Dataset files (DESIGN.md "Dataset folder"): what a real inspection has, and the truth.

observed/ holds only what a real probe gives (video, nominal calibration, what the
inspector knows about the pipe); truth/ holds the exact poses, surface, atlas,
centreline, defects and optional depth. All files SI, written atomically.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .camera_models import CameraModel
from .centreline import sample_centreline
from .fileio import write_json, write_ply, write_png, write_text
from .geometry import concat_meshes, defect_fraction
from .imaging import to_uint8
from .scene import SceneModel
from .seeding import stream
from .sensors import quaternion_xyzw
from .spec import Spec

FRAME_NAME = "{:06d}.png"  # image names in truth/model and in the pipeline's frames/


def frame_name(index: int) -> str:
    return FRAME_NAME.format(index)


# --------------------------------------------------------------------------- observed


def nominal_camera(spec: Spec, true: CameraModel) -> CameraModel:
    """The calibration an inspector would have: the truth, perturbed by calibration_error."""
    err = spec.probe.camera.calibration_error
    if err == 0 or true.model == "EQUIRECTANGULAR":
        return true
    rng = stream(spec.seed, "calibration")
    p = np.array(true.params, dtype=np.float64)
    p[0:2] *= 1 + err * rng.normal(size=2)
    p[2] += err * true.width * rng.normal()
    p[3] += err * true.height * rng.normal()
    if true.model == "OPENCV_FISHEYE":
        p[4:8] += err * 0.1 * rng.normal(size=4)
    return CameraModel(true.model, true.width, true.height, tuple(p.tolist()), true.max_theta)


def inspection_info(spec: Spec) -> dict[str, Any]:
    """What the inspector knows: nominal shape and size, frame rate, probe, distance."""
    pipe = spec.pipe
    info: dict[str, Any] = {"section": pipe.section}
    if pipe.section == "round":
        info["diameter_m"] = pipe.diameter
    else:
        info["width_m"], info["height_m"] = pipe.width, pipe.height
    sizes = [
        seg.diameter if pipe.section == "round" else (seg.width, seg.height)
        for seg in pipe.segments
        if seg.type == "reducer"
    ]
    if sizes:
        info["reduces_to"] = sizes
    info.update(
        material=spec.wall.material,
        frame_rate_hz=spec.probe.camera.frame_rate,
        camera="camera.json",
        mount=spec.probe.mount,
        probe={
            "leds": spec.probe.leds.count,
            "led_ring_radius_m": spec.probe.leds.ring_radius,
            "platform": spec.probe.platform,
        },
        inserted_length_m=spec.motion.travel(),
        vertical=abs(abs(pipe.inclination) - math.pi / 2) < 1e-6,
    )
    return info


def write_observed_static(root: Path, model: SceneModel) -> None:
    obs = root / "observed"
    write_json(obs / "camera.json", nominal_camera(model.spec, model.camera).to_json())
    write_json(obs / "inspection.json", inspection_info(model.spec))


# --------------------------------------------------------------------------- truth


def tum_lines(times: np.ndarray, poses: np.ndarray) -> str:
    rows = []
    for t, pose in zip(times, poses, strict=True):
        q = quaternion_xyzw(pose[:3, :3])
        x, y, z = pose[:3, 3]
        rows.append(f"{t:.6f} {x:.9f} {y:.9f} {z:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}")
    return "\n".join(rows) + "\n"


def write_colmap_model(path: Path, camera: CameraModel, poses: np.ndarray) -> None:
    """The true cameras and poses as a COLMAP model (one camera, trivial rig, one frame each)."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera(
        model=camera.model,
        width=camera.width,
        height=camera.height,
        params=list(camera.params),
        camera_id=1,
    )
    rec.add_camera_with_trivial_rig(cam)
    for k, pose in enumerate(poses):
        cam_from_world = np.linalg.inv(pose)[:3, :4]
        image = pycolmap.Image(name=frame_name(k), camera_id=1, image_id=k + 1)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(cam_from_world))
    path.mkdir(parents=True, exist_ok=True)
    rec.write(str(path))


def defect_records(model: SceneModel) -> list[dict[str, Any]]:
    spec, cl = model.spec, model.centreline
    out = []
    for d in spec.defects:
        f = defect_fraction(spec, cl, d.s, d.theta)
        pts, tan, ups = cl.frames(np.array([d.s]))
        record = d.model_dump()
        record.update(
            perimeter_fraction=f,
            perimeter_position_m=f * float(cl.perimeter(np.array([d.s]))[0]),
            atlas_px=[
                (d.s - model.grid.s_start) * model.grid.px_per_m - 0.5,
                f * model.grid.width_px - 0.5,
            ],
        )
        out.append(record)
    return out


def write_truth_static(root: Path, model: SceneModel, times: np.ndarray, poses: np.ndarray):
    """Everything in truth/ that does not need rendered frames."""
    truth = root / "truth"
    write_text(truth / "trajectory.tum", tum_lines(times, poses))
    write_colmap_model(truth / "model", model.camera, poses)
    solid = concat_meshes([s.mesh for s in model.surfaces if s.kind != "water"])
    write_ply(truth / "surface.ply", solid.vertices, solid.faces, solid.normals)
    for s in model.surface("water"):
        write_ply(truth / "water.ply", s.mesh.vertices, s.mesh.faces, s.mesh.normals)
    wall = model.surface("wall")[0]
    write_png(truth / "atlas.png", to_uint8(wall.maps.albedo))
    write_json(
        truth / "atlas.json",
        model.grid.to_json() | {"encoding": "sRGB", "content": "wall albedo (base colour)"},
    )
    write_json(truth / "centreline.json", sample_centreline(model.centreline, spacing=1e-3))
    write_json(
        truth / "defects.json",
        {
            "defects": defect_records(model),
            "deposits": [d.model_dump() for d in model.spec.deposits],
            "water": model.spec.water.model_dump() if model.spec.water else None,
            "leaves": model.spec.leaves.model_dump() if model.spec.leaves else None,
        },
    )
