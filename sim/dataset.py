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

from formats.centreline import write_centreline
from formats.files import write_json
from formats.images import write_png
from formats.laser import write_laser
from formats.layout import DATASET
from formats.names import frame_name
from formats.observed import write_camera, write_inspection
from formats.ply import write_mesh_ply
from formats.steps import Steps, write_steps
from formats.tum import write_tum

from .camera_models import CameraModel
from .centreline import sample_centreline
from .geometry import concat_meshes, defect_fraction
from .imaging import to_uint8
from .laser import laser_geometry
from .scene import SceneModel
from .seeding import stream
from .spec import NominalError, Spec
from .wall import atlas_albedo

# --------------------------------------------------------------------------- observed


def nominal_error(spec: Spec) -> NominalError:
    """The nominal camera's error, a bare number e read as (e, e, 0.1 e)."""
    err = spec.probe.camera.calibration_error
    if isinstance(err, NominalError):
        return err
    return NominalError(focal=err, principal_point=err, distortion=0.1 * err)


def nominal_camera(spec: Spec, true: CameraModel) -> CameraModel:
    """The calibration an inspector would have: the truth, perturbed by calibration_error."""
    err = nominal_error(spec)
    if err == NominalError() or true.model == "EQUIRECTANGULAR":
        return true
    rng = stream(spec.seed, "calibration")
    p = np.array(true.params, dtype=np.float64)
    p[0:2] *= 1 + err.focal * rng.normal(size=2)
    p[2] += err.principal_point * true.width * rng.normal()
    p[3] += err.principal_point * true.height * rng.normal()
    if true.model == "OPENCV_FISHEYE":
        p[4:8] += err.distortion * rng.normal(size=4)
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
            "camera_lenses": 1 if spec.probe.camera.stitch is None else 2,
        },
        inserted_length_m=spec.motion.travel(),
        vertical=abs(abs(pipe.inclination) - math.pi / 2) < 1e-6,
    )
    return info


def robot_steps(spec: Spec, frames: int) -> Steps:
    """What a stepping robot's controller logs: k steps after the first frame."""
    step = spec.motion.step
    return Steps(step, np.arange(frames) * step)


def write_observed_static(root: Path, model: SceneModel, frames: int) -> None:
    spec = model.spec
    obs = root / DATASET.observed
    write_camera(obs / DATASET.camera, nominal_camera(spec, model.camera).to_json())
    write_inspection(obs / DATASET.inspection, inspection_info(spec))
    if spec.probe.laser is not None:  # the datasheet's geometry: no misalignment
        write_laser(obs / DATASET.laser, laser_geometry(spec, nominal=True))
    if spec.motion.kind == "steps":
        write_steps(obs / DATASET.steps, robot_steps(spec, frames))


# --------------------------------------------------------------------------- truth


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
    truth = root / DATASET.truth
    if model.spec.probe.laser is not None:
        write_laser(truth / DATASET.laser, laser_geometry(model.spec))
    write_tum(truth / DATASET.trajectory, times, poses)
    write_camera(truth / DATASET.camera, model.camera.to_json())  # what rendered the frames
    write_colmap_model(truth / DATASET.model, model.camera, poses)
    solid = concat_meshes([s.mesh for s in model.surfaces if s.kind != "water"])
    write_mesh_ply(truth / DATASET.surface, solid.vertices, solid.faces, solid.normals)
    for s in model.surface("water"):
        write_mesh_ply(truth / DATASET.water, s.mesh.vertices, s.mesh.faces, s.mesh.normals)
    wall = model.surface("wall")[0]
    write_png(truth / DATASET.atlas, to_uint8(atlas_albedo(wall.maps)), compression=6)
    write_json(
        truth / DATASET.atlas_grid,
        model.grid.to_json(encoding="sRGB", content="wall albedo (base colour)"),
    )
    write_centreline(truth / DATASET.centreline, sample_centreline(model.centreline, spacing=1e-3))
    write_json(
        truth / DATASET.defects,
        {
            "defects": defect_records(model),
            "deposits": [d.model_dump() for d in model.spec.deposits],
            "water": model.spec.water.model_dump() if model.spec.water else None,
            "leaves": model.spec.leaves.model_dump() if model.spec.leaves else None,
        },
    )
