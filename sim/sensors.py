"""A Mitsuba sensor for COLMAP camera models, with motion blur over the shutter interval.

Mitsuba 3 has no fisheye or equirectangular sensor, so this one is written in Python on
top of `sim.camera_models` (the same functions the truth and the tests use). It stays
vectorised: Dr.Jit traces it into the render kernel. The pose is given OpenCV-style,
world_from_cam, at shutter open and close; each ray interpolates between them by its
time sample (Mitsuba 3.9 has no animated transforms).
"""

from __future__ import annotations

import numpy as np

from formats.tum import matrix_to_quat

from .camera_models import CameraModel, DualFisheye, drjit_namespace, unproject

PLUGIN = "borebench_camera"


def register(camera: CameraModel, stitch: DualFisheye | None = None) -> str:
    """Register the sensor plugin for this camera; returns the plugin name to use.

    With ``stitch`` an equirectangular camera is rendered as two stitched fisheyes: each
    sample looks from the lens that shows its direction, chosen at random in the blend
    band with the lens' weight, so the pixels there average to the stitcher's cross-fade.
    """
    import drjit as dr
    import mitsuba as mi

    xp = drjit_namespace()

    class ColmapSensor(mi.Sensor):
        def __init__(self, props: mi.Properties) -> None:
            super().__init__(props)
            self.camera = camera
            self.t_open = mi.Point3f(0, 0, 0)
            self.t_close = mi.Point3f(0, 0, 0)
            self.q_open = mi.Vector4f(0, 0, 0, 1)
            self.q_close = mi.Vector4f(0, 0, 0, 1)
            for v in (self.t_open, self.t_close, self.q_open, self.q_close):
                dr.make_opaque(v)

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            cam = self.camera
            x, y, z, valid = unproject(cam, sample2.x * cam.width, sample2.y * cam.height, xp)
            # Pose at this ray's time: normalised lerp of rotations (shutter-short arcs).
            a = dr.clip(time, 0.0, 1.0)
            q = dr.normalize(dr.lerp(self.q_open, self.q_close, a))
            origin = dr.lerp(self.t_open, self.t_close, a)
            if stitch is not None:
                # RGB variants draw no aperture or wavelength sample: hash the film sample.
                h = dr.sin(12.9898 * sample2.x + 78.233 * sample2.y + 37.719 * time) * 43758.5453
                front = h - dr.floor(h) < stitch.front_weight(z, xp)
                oz, (x, y, z) = stitch.ray(x, y, z, front, xp)
                origin += _rotate(q, mi.Vector3f(0.0, 0.0, oz))
            d = _rotate(q, mi.Vector3f(x, y, z))
            ray = mi.Ray3f(origin, dr.normalize(d), time, [])
            return ray, dr.select(valid & active, mi.Spectrum(1.0), mi.Spectrum(0.0))

        def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
            ray, weight = self.sample_ray(time, sample1, sample2, sample3, active)
            return mi.RayDifferential3f(ray), weight

        def bbox(self):
            p = mi.ScalarPoint3f(np.array(self.t_open, dtype=np.float64).ravel()[:3])
            return mi.ScalarBoundingBox3f(p)

        def traverse(self, callback):
            super().traverse(callback)
            for name in ("t_open", "t_close", "q_open", "q_close"):
                callback.put(name, getattr(self, name), mi.ParamFlags.NonDifferentiable)

        def parameters_changed(self, keys=None):
            # New poses arrive as literals; opaque values keep one compiled kernel for all
            # frames instead of a recompile per frame.
            for v in (self.t_open, self.t_close, self.q_open, self.q_close):
                dr.make_opaque(v)
            super().parameters_changed(keys or [])

        def to_string(self):
            c = self.camera
            return f"ColmapSensor[{c.model} {c.width}x{c.height} {c.params}]"

    def _rotate(q, v):
        # v' = v + 2w (q × v) + 2 q × (q × v), q = (x, y, z) imaginary part, w real.
        u = mi.Vector3f(q.x, q.y, q.z)
        t = 2.0 * dr.cross(u, v)
        return v + q.w * t + dr.cross(u, t)

    mi.register_sensor(PLUGIN, lambda props: ColmapSensor(props))
    return PLUGIN


def set_pose(params: object, key: str, world_from_cam_open: np.ndarray, world_from_cam_close):
    """Write shutter-open/close poses (4 × 4, OpenCV camera frame) into traversed params."""
    import mitsuba as mi

    q0 = matrix_to_quat(world_from_cam_open[:3, :3])
    q1 = matrix_to_quat(world_from_cam_close[:3, :3])
    if np.dot(q0, q1) < 0:  # shortest arc
        q1 = -q1
    params[f"{key}.q_open"] = mi.Vector4f(*map(float, q0))
    params[f"{key}.q_close"] = mi.Vector4f(*map(float, q1))
    params[f"{key}.t_open"] = mi.Point3f(*map(float, world_from_cam_open[:3, 3]))
    params[f"{key}.t_close"] = mi.Point3f(*map(float, world_from_cam_close[:3, 3]))
