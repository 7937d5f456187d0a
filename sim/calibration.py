"""The laser's calibration clip (002): the probe stepped through a reference pipe.

002 aligns the probe co-linear with a 3D-printed pipe of known diameter whose wall has
recesses measured with a FARO arm, on two translation stages and a tip/tilt stage, and
films the laser ring in it. Here the reference pipe is a straight round pipe of
`diameter` with a ring of round recesses (pits) at `recess_s`; the probe keeps the
inspection's camera and laser (misalignment included: that is what calibration finds)
and sits on the pipe axis, its optical axis along it, stepped by `step`.

observed/calibration/laser/ holds `video.mp4` and `target.json`:

    {"pipe": {"section": "round", "diameter_m": …, "length_m": …},
     "features": [{"type": "recess", "s_m": …, "theta_rad": …, "diameter_m": …,
                   "depth_m": …}, …],
     "stages": {"frame": "pipe", "axis": "optical_axis = pipe axis",
                "positions_m": [s of the camera centre at each frame, …]},
     "frame_rate_hz": …}

In the pipe frame s runs along the axis from the pipe's start and θ from the top
(clockwise looking along +s; the camera's image top is θ = 0).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .seeding import stream_seed
from .spec import Environment, Motion, Pipe, Pit, Spec, Wall

CLIP = "laser"  # observed/calibration/laser/
TARGET = "target.json"


def reference_spec(spec: Spec) -> Spec:
    """The scene of the calibration clip: the same probe in the reference pipe.

    Built from the validated spec's own models (SI values, so no re-parsing of units);
    the probe is copied as it is, its laser's misalignment included.
    """
    cal = spec.probe.laser.calibration
    pits = [
        Pit(
            type="pit",
            s=f"{cal.recess_s} m",
            theta=f"{360 * k / cal.recesses} deg",
            diameter=f"{cal.recess_diameter} m",
            depth=f"{cal.recess_depth} m",
        )
        for k in range(cal.recesses)
    ]
    pipe = Pipe(
        section="round",
        diameter=f"{cal.diameter} m",
        wall_thickness="3 mm",
        segments=[{"type": "straight", "length": f"{cal.length} m"}],
    )
    wall = Wall(
        material="pvc", richness="poor", colour=(0.8, 0.8, 0.78), atlas_resolution="4 px/mm"
    )
    motion = Motion(
        kind="steps",
        start=f"{cal.start} m",
        length=f"{(cal.frames - 1) * cal.step} m",
        step=f"{cal.step} m",
    )
    laser = spec.probe.laser.model_copy(update={"calibration": None})
    return spec.model_copy(
        update={
            "name": f"{spec.name}-laser-calibration",
            "seed": stream_seed(spec.seed, "laser-calibration"),
            "pipe": pipe,
            "wall": wall,
            "defects": pits,
            "deposits": [],
            "water": None,
            "leaves": None,
            "motion": motion,
            "environment": Environment(),
            "render": spec.render.model_copy(update={"frames": None, "depth": False}),
            "probe": spec.probe.model_copy(update={"laser": laser}),
        }
    )


def target_json(ref: Spec, positions: np.ndarray) -> dict[str, Any]:
    return {
        "pipe": {
            "section": "round",
            "diameter_m": ref.pipe.diameter,
            "length_m": ref.pipe.length(),
        },
        "features": [
            {
                "type": "recess",
                "s_m": d.s,
                "theta_rad": d.theta,
                "diameter_m": d.diameter,
                "depth_m": d.depth,
            }
            for d in ref.defects
        ],
        "stages": {
            "frame": "pipe",
            "axis": "optical_axis = pipe axis",
            "positions_m": [float(p) for p in positions],
        },
        "frame_rate_hz": ref.probe.camera.frame_rate,
    }
