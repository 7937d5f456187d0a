"""Probe trajectories: along the centreline with speed changes, offset, tilt, shake and sway.

Every random element comes from the scene seed. Motion is a function of continuous time
so that the pose at shutter open and close (motion blur) is exact. Poses are
world_from_cam 4 × 4 matrices with OpenCV camera axes (x right, y down, z forward).

A 'steps' motion is a robot's (002): the probe advances by exact steps along the optical
axis of its first frame and stands still while each frame is exposed.

Mounts: 'axial' puts the optical axis along +s with the image top toward θ = 0 (a
videoscope, a crawler camera); 'transverse' puts the camera's down axis along +s and its
optical axis toward θ = 0 (a 360° camera hanging upright in a shaft).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .centreline import Centreline
from .seeding import stream
from .spec import Spec, SpecError


def band_noise(
    rng: np.random.Generator, f_lo: float, f_hi: float, n: int = 24
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random sinusoids (frequency, phase, amplitude) with unit RMS between f_lo and f_hi."""
    freq = np.exp(rng.uniform(math.log(f_lo), math.log(f_hi) + 1e-12, n))
    phase = rng.uniform(0, 2 * math.pi, n)
    amp = np.full(n, math.sqrt(2.0 / n))
    return freq, phase, amp


def eval_noise(components: tuple[np.ndarray, np.ndarray, np.ndarray], t: np.ndarray):
    """Sum of the sinusoids at times t."""
    freq, phase, amp = components
    t = np.asarray(t, dtype=np.float64)
    return np.sin(2 * math.pi * t[..., None] * freq + phase) @ amp


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3)."""
    w = np.asarray(w, dtype=np.float64)
    angle = np.linalg.norm(w, axis=-1)
    axis = w / np.maximum(angle, 1e-300)[..., None]
    k = np.zeros(w.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = axis[..., 2], -axis[..., 1], axis[..., 0]
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


@dataclass
class Trajectory:
    """The probe's motion through the pipe, as a function of time."""

    spec: Spec
    cl: Centreline
    s_of_t: tuple[np.ndarray, np.ndarray]  # (times, s) table of the along-pipe position
    noise: dict[str, list]

    def s(self, t: np.ndarray) -> np.ndarray:
        """Position along the centreline at times t (before axial shake)."""
        return np.interp(t, *self.s_of_t)

    def _bands(self, name: str, t: np.ndarray, rms: list[float]) -> np.ndarray:
        return sum(
            (r * eval_noise(c, t) for c, r in zip(self.noise[name], rms, strict=True) if r),
            np.zeros_like(t),
        )

    def section_offset(self, t: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Camera offset from the centreline in the section plane (x right, y up), (N, 2)."""
        m = self.spec.motion
        mean = m.offset * np.array([math.sin(m.offset_angle), math.cos(m.offset_angle)])
        drift = np.stack([eval_noise(self.noise["drift"][k], t) for k in range(2)], -1)
        per_axis = [b.translation / math.sqrt(2) for b in m.shake]
        shake = np.stack([self._bands(f"shake_{a}", t, per_axis) for a in ("x", "y")], -1)
        off = mean + m.drift * drift + shake
        off[:, 1] += self.bump_height(s)
        return off

    def bump_height(self, s: np.ndarray) -> np.ndarray:
        b = self.spec.motion.bumps
        if b is None:
            return np.zeros_like(s)
        phase = np.mod(s, b.spacing)
        return np.where(phase < b.length, b.height * np.sin(math.pi * phase / b.length) ** 2, 0.0)

    def bump_pitch(self, s: np.ndarray) -> np.ndarray:
        """Pitch of the crawler on a bump: the slope of the bump profile."""
        b = self.spec.motion.bumps
        if b is None:
            return np.zeros_like(s)
        phase = np.mod(s, b.spacing)
        slope = b.height * math.pi / b.length * np.sin(2 * math.pi * phase / b.length)
        return np.where(phase < b.length, np.arctan(slope), 0.0)

    def world_from_cam(self, t: np.ndarray) -> np.ndarray:
        """Poses at times t, (N, 4, 4)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        m = self.spec.motion
        s = self.s(t) + self._bands("axial", t, [b.axial for b in m.shake])
        s = np.clip(s, 0.0, self.cl.length)
        pts, tan, ups = self.cl.frames(s)
        right = np.cross(tan, ups)
        off = self.section_offset(t, s)
        pos = pts + off[:, :1] * right + off[:, 1:] * ups
        rot = self._base_rotation(tan, ups, right)
        # Roll about the pipe axis, then tilt of the probe axis toward tilt_angle.
        roll = m.roll + m.roll_drift * eval_noise(self.noise["roll"][0], t)
        rot = rotation_about_many(tan, roll) @ rot
        tilt_dir = math.cos(m.tilt_angle) * ups + math.sin(m.tilt_angle) * right
        rot = rotation_about_many(_unit(np.cross(tan, tilt_dir)), np.full(len(t), m.tilt)) @ rot
        # A crawler pitches over bumps about the section's right axis.
        rot = rotation_about_many(right, -self.bump_pitch(s)) @ rot
        # Shake and sway: small rotations in the camera frame.
        w = np.stack(
            [
                self._bands("rot_x", t, [b.rotation for b in m.shake]),
                self._bands("rot_y", t, [b.rotation for b in m.shake]),
                self._bands("rot_z", t, [b.roll for b in m.shake]),
            ],
            -1,
        )
        rot = rot @ so3_exp(w)
        out = np.tile(np.eye(4), (len(t), 1, 1))
        out[:, :3, :3], out[:, :3, 3] = rot, pos
        return out

    def _base_rotation(self, tan, ups, right) -> np.ndarray:
        if self.spec.probe.mount == "axial":
            cols = (right, -ups, tan)  # x right, y down (image top toward θ = 0), z along +s
        else:
            cols = (right, tan, ups)  # y (image down) along +s, z toward θ = 0
        return np.stack(cols, axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-12, v / np.maximum(n, 1e-300), np.array([1.0, 0.0, 0.0]))


def rotation_about_many(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices about per-sample unit axes (N, 3) by angles (N,) or a scalar."""
    angles = np.broadcast_to(np.asarray(angles, dtype=np.float64), axes.shape[:1])
    return so3_exp(axes * angles[:, None])


def _speed_profile(spec: Spec, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    m = spec.motion
    duration = m.total_duration()
    t = np.linspace(0.0, duration, max(2, int(duration * 1000)) + 1)
    noise = eval_noise(band_noise(rng, 0.5 / m.speed_period, 2.0 / m.speed_period), t)
    # An amplitude: the speed stays within mean · (1 ± variation); stop-and-go at 1 (the
    # probe dips to a halt but never reverses).
    v = np.maximum(1.0 + m.speed_variation * noise / np.abs(noise).max(), 0.0)
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    dist *= m.travel() / dist[-1]  # the spec's travel and mean speed hold exactly
    return t, m.start + dist


def _bounded(rng: np.random.Generator, m, dims: int) -> list:
    """Slow wandering whose largest excursion over the video is exactly 1 (an amplitude)."""
    comps = [band_noise(rng, 0.5 / m.drift_period, 2.0 / m.drift_period) for _ in range(dims)]
    t = np.linspace(0.0, m.total_duration(), max(2, int(m.total_duration() * 100)) + 1)
    peak = np.linalg.norm(np.stack([eval_noise(c, t) for c in comps], -1), axis=-1).max()
    return [(f, p, a / peak) for f, p, a in comps]


_STILL = (np.ones(1), np.zeros(1), np.zeros(1))  # a sinusoid of zero amplitude


@dataclass
class StepTrajectory(Trajectory):
    """A robot's straight steps: frame k at the first pose moved k steps along its z axis."""

    first: np.ndarray | None = None  # world_from_cam of frame 0
    count: int = 1

    def step_index(self, t: np.ndarray) -> np.ndarray:
        fps = self.spec.probe.camera.frame_rate
        return np.clip(np.floor(np.asarray(t) * fps + 1e-9), 0, self.count - 1)

    def world_from_cam(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.tile(self.first, (len(t), 1, 1))
        travel = self.step_index(t) * self.spec.motion.step
        out[:, :3, 3] += travel[:, None] * self.first[:3, 2]
        return out

    def _nearest(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest centreline position s and the offset from it (right, up) of the camera."""
        pos = self.world_from_cam(t)[:, :3, 3]
        grid = np.linspace(0.0, self.cl.length, max(2, int(self.cl.length / 2e-4)) + 1)
        pts, tan, ups = self.cl.frames(grid)
        k = np.argmin(((pos[:, None] - pts[None]) ** 2).sum(-1), axis=1)
        d = pos - pts[k]
        right = np.cross(tan[k], ups[k])
        return grid[k], np.stack([(d * right).sum(-1), (d * ups[k]).sum(-1)], -1)

    def s(self, t: np.ndarray) -> np.ndarray:
        s = self._nearest(np.atleast_1d(t))[0]
        return s if np.ndim(t) else s[0]  # the shape of t, as np.interp gives it

    def section_offset(self, t: np.ndarray, s: np.ndarray) -> np.ndarray:
        return self._nearest(np.atleast_1d(t))[1]


def make_step_trajectory(spec: Spec, cl: Centreline) -> StepTrajectory:
    """The robot's path: the first pose as a push at the start would have it, then steps."""
    m = spec.motion
    table = (np.array([0.0, 1.0]), np.array([m.start, m.start]))
    noise: dict[str, list] = {"drift": [_STILL, _STILL], "roll": [_STILL]}
    noise.update({k: [] for k in ("shake_x", "shake_y", "axial", "rot_x", "rot_y", "rot_z")})
    first = Trajectory(spec, cl, table, noise).world_from_cam(np.array([0.0]))[0]
    return StepTrajectory(spec, cl, table, noise, first=first, count=m.step_count())


def make_trajectory(spec: Spec, cl: Centreline) -> Trajectory:
    if spec.motion.kind == "steps":
        return make_step_trajectory(spec, cl)
    rng = stream(spec.seed, "motion")
    m = spec.motion
    table = _speed_profile(spec, rng)
    noise: dict[str, list] = {
        "drift": _bounded(rng, m, 2),
        "roll": _bounded(rng, m, 1),
    }
    for name in ("shake_x", "shake_y", "axial", "rot_x", "rot_y", "rot_z"):
        noise[name] = [band_noise(rng, *b.frequencies) for b in m.shake]
    return Trajectory(spec, cl, table, noise)


def frame_count(spec: Spec) -> int:
    """Frames of the whole video, before render.frames caps it."""
    if spec.motion.kind == "steps":
        return spec.motion.step_count()
    fps = spec.probe.camera.frame_rate
    return max(1, int(math.floor(spec.motion.total_duration() * fps + 1e-9)))


def frame_times(spec: Spec) -> np.ndarray:
    """Mid-exposure timestamps of the video frames (s); frame k's shutter opens at k/fps."""
    cam = spec.probe.camera
    n = frame_count(spec)
    if spec.render.frames is not None:
        n = min(n, spec.render.frames)
    return np.arange(n) / cam.frame_rate + cam.shutter / 2


def check_clearance(spec: Spec, traj: Trajectory, times: np.ndarray) -> None:
    """Refuse trajectories that would put the probe head through the wall."""
    s = traj.s(times)
    reach = np.linalg.norm(traj.section_offset(times, s), axis=1).max() + spec.probe.radius
    room = spec.pipe.min_half_size()
    if reach > room:
        raise SpecError(
            f"motion: the probe reaches {reach * 1e3:.3g} mm from the axis but the pipe's half "
            f"size is {room * 1e3:.3g} mm (reduce offset, drift or shake)"
        )
