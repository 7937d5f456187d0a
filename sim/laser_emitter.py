"""A Mitsuba emitter for the laser's sheet (or cone) of light, evaluated analytically.

One delta-position emitter at the laser apex whose radiant intensity depends only on the
angle β between a direction and the laser axis: I(β) = P g(β − α/2) / (2π sin β), g the
unit-area Gaussian of the sheet's thickness, so the whole ring carries the power P. The
integrator's shadow rays give occlusion by the wall's relief; its BSDF sampling gives the
glossy reflections (ghost rings) where max_depth allows a bounce. Written in Python like
the camera sensor; it stays vectorised, and a single emitter evaluates every wall point
exactly (a ring of textured projectors would be picked one at a time by light sampling,
a 1-in-N lottery that makes the thin stripe noisy).
"""

from __future__ import annotations

import math

import numpy as np

PLUGIN = "borebench_laser"
_registered = False


def register() -> str:
    """Register the emitter plugin once; returns its name."""
    global _registered
    if _registered:
        return PLUGIN
    import drjit as dr
    import mitsuba as mi

    class LaserSheet(mi.Emitter):
        def __init__(self, props: mi.Properties) -> None:
            super().__init__(props)
            self.half_angle = float(props.get("half_angle", math.pi / 2))
            self.sigma = float(props.get("sigma", 0.005))
            self.power = float(props.get("power", 0.005))
            c = props.get("colour", mi.ScalarColor3f(1, 0, 0))
            self.colour = mi.Color3f(c[0], c[1], c[2])
            self.apex = mi.Point3f(0, 0, 0)
            self.axis = mi.Vector3f(0, 0, 1)
            self.m_flags = mi.EmitterFlags.DeltaPosition
            dr.make_opaque(self.apex, self.axis)

        def _intensity(self, v):
            """Radiant intensity (W/sr per colour unit) along unit directions v."""
            cos_b = dr.clip(dr.dot(v, self.axis), -1.0, 1.0)
            beta = dr.acos(cos_b)
            sin_b = dr.maximum(dr.sqrt(dr.maximum(1.0 - cos_b * cos_b, 0.0)), 1e-4)
            x = (beta - self.half_angle) / self.sigma
            gauss = dr.exp(-0.5 * x * x) / (self.sigma * math.sqrt(2 * math.pi))
            return self.power * gauss / (2 * math.pi * sin_b)

        def sample_direction(self, it, sample, active=True):
            ds = dr.zeros(mi.DirectionSample3f)
            ds.p = mi.Point3f(self.apex)
            d = ds.p - it.p
            dist2 = dr.squared_norm(d)
            ds.dist = dr.sqrt(dist2)
            ds.d = d / ds.dist
            ds.n = -ds.d
            ds.time = it.time
            ds.pdf = 1.0
            ds.delta = True
            ds.emitter = mi.EmitterPtr(self)
            value = self.colour * (self._intensity(-ds.d) / dist2)
            return ds, dr.select(active, mi.Spectrum(value), mi.Spectrum(0.0))

        def pdf_direction(self, it, ds, active=True):
            return mi.Float(0.0)

        def eval_direction(self, it, ds, active=True):
            d = ds.p - it.p
            dist2 = dr.squared_norm(d)
            value = self.colour * (self._intensity(-dr.normalize(d)) / dist2)
            return dr.select(active, mi.Spectrum(value), mi.Spectrum(0.0))

        def eval(self, si, active=True):
            return mi.Spectrum(0.0)

        def sample_position(self, time, sample, active=True):
            ps = dr.zeros(mi.PositionSample3f)
            ps.p, ps.n, ps.time, ps.pdf, ps.delta = mi.Point3f(self.apex), self.axis, time, 1, True
            return ps, mi.Float(1.0)

        def sample_ray(
            self, time, wavelength_sample, spatial_sample, direction_sample, active=True
        ):
            # Light tracing is not used by the path tracer; a zero-weight ray keeps it valid.
            ray = mi.Ray3f(mi.Point3f(self.apex), self.axis, time, [])
            return ray, mi.Spectrum(0.0)

        def sample_wavelengths(self, si, sample, active=True):
            return mi.Spectrum(1.0), mi.Spectrum(1.0)

        def bbox(self):
            return mi.ScalarBoundingBox3f()

        def traverse(self, callback):
            super().traverse(callback)
            callback.put("apex", self.apex, mi.ParamFlags.NonDifferentiable)
            callback.put("axis", self.axis, mi.ParamFlags.NonDifferentiable)

        def parameters_changed(self, keys=None):
            # Per-frame poses arrive as literals; opaque keeps one compiled kernel.
            dr.make_opaque(self.apex, self.axis)
            super().parameters_changed(keys or [])

        def to_string(self):
            return f"LaserSheet[half_angle={self.half_angle}, sigma={self.sigma}]"

    mi.register_emitter(PLUGIN, lambda props: LaserSheet(props))
    _registered = True
    return PLUGIN


def emitter_dict(half_angle: float, sigma: float, power: float, colour: tuple) -> dict:
    """The scene-dictionary entry of the laser (its pose is set per frame)."""
    import mitsuba as mi

    return {
        "type": register(),
        "half_angle": float(half_angle),
        "sigma": float(sigma),
        "power": float(power),
        "colour": mi.ScalarColor3f(*map(float, colour)),
    }


def set_laser_pose(params: object, key: str, apex: np.ndarray, axis: np.ndarray) -> None:
    """World apex and unit axis of the laser for this frame."""
    import mitsuba as mi

    params[f"{key}.apex"] = mi.Point3f(*map(float, apex))
    params[f"{key}.axis"] = mi.Vector3f(*map(float, axis / np.linalg.norm(axis)))
