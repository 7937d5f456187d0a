"""Lights carried by the probe, as poses in the camera frame (OpenCV axes).

The ring of LEDs sits around the probe's travel axis: the optical axis for an 'axial'
mount (a ring around a videoscope lens), the camera's vertical axis for a 'transverse'
mount (lights around a 360° camera). 'forward' beams point along the travel direction,
'radial' beams point outward at the walls; `tilt` turns them outward (forward) or
toward the travel direction (radial).
"""

from __future__ import annotations

import math

import numpy as np

from .spec import Probe


def travel_axes(mount: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(travel axis, two axes across it) in the camera frame."""
    if mount == "axial":
        return np.array([0.0, 0, 1]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    return np.array([0.0, 1, 0]), np.array([0.0, 0, 1]), np.array([1.0, 0, 0])


def frame_from_direction(position: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """4 × 4 pose whose +z is `direction` (Mitsuba lights shine along local +z)."""
    z = direction / np.linalg.norm(direction)
    helper = np.array([0.0, 0, 1]) if abs(z[2]) < 0.9 else np.array([1.0, 0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, y, z, position
    return out


def led_poses(probe: Probe) -> list[np.ndarray]:
    """cam_from_led for every LED of the probe."""
    leds = probe.leds
    axis, a, b = travel_axes(probe.mount)
    poses = []
    for k in range(leds.count):
        phi = 2 * math.pi * (k + 0.5) / leds.count
        out = math.cos(phi) * a + math.sin(phi) * b
        pos = leds.ring_radius * out + leds.offset * axis
        if leds.pointing == "forward":
            d = math.cos(leds.tilt) * axis + math.sin(leds.tilt) * out
        else:
            d = math.cos(leds.tilt) * out + math.sin(leds.tilt) * axis
        poses.append(frame_from_direction(pos, d))
    return poses
