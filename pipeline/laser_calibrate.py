"""Stage: the laser's geometry relative to the camera, from a reference-pipe clip (002).

002 calibrates baseline and opening angle, and aligns the laser plane (pitch, yaw) in a
3D-printed pipe of known diameter with the camera's pose in it known. Here: every frame
of the clip `observed/calibration/laser/` is ring-extracted as in `laser_rings`; each
stripe ray, put in the pipe's frame by the frame's known pose, meets the pipe wall (a
cylinder of the known diameter about the pipe frame's z axis), which gives points on the
laser surface in the camera frame; the plane (or cone) is fitted to them
(laser_geometry.calibrate_laser). Without a clip the nominal laser.json is used and
`laser_calibration.json` says so.

The clip folder holds `video.mp4` and `target.json` (formats.laser.CalibrationTarget:
the reference pipe's diameter, and the stage position of the camera on its axis for every
clip frame; docs/simulator.md).
"""

from __future__ import annotations

import logging
import math
import shutil
from pathlib import Path

import numpy as np
from pydantic import Field

from formats.errors import InputError
from formats.files import write_json
from formats.laser import laser_dict, read_calibration_target, read_laser, write_laser
from formats.layout import DATASET, RUN
from formats.observed import read_camera

from .laser_geometry import RingConf, calibrate_laser, scan_for, stripe_points_in_pipe
from .laser_video import video_rings
from .stage import Observed, Produced, StageConf

log = logging.getLogger(__name__)

NAME = "laser_calibrate"
CLIP = f"{DATASET.calibration}/laser"
INPUTS = {
    "laser": Observed(DATASET.laser),
    "camera": Produced(RUN.camera),
    "clip": Observed(CLIP, optional=True),
}
OUTPUTS = (RUN.laser, "laser_calibration.json")


class Conf(StageConf):
    """use_clip: calibrate where a clip exists (else the nominal laser is used);
    fit_opening_angle: fit α too (a cone; a plane's α stays nominal); min_points: fewest
    wall points to accept a calibration; band: as laser_rings, around the reference
    pipe's radius."""

    use_clip: bool = True
    fit_opening_angle: bool = False
    min_points: int = Field(200, ge=10)
    n_angles: int = Field(1440, ge=16)
    band: tuple[float, float] = (0.75, 1.3)


confs = {"reference-pipe": Conf(), "nominal": Conf(use_clip=False)}


def calibrate_from_clip(conf: Conf, clip: Path, camera, nominal) -> tuple:
    target = read_calibration_target(clip / "target.json")
    radius = target.diameter_m / 2
    scan = scan_for(camera, nominal, radius, conf.n_angles, 0.5, conf.band, 3.0)
    points = []
    for index, found in video_rings(clip / DATASET.video, scan, RingConf()):
        if index >= len(target.positions_m):
            raise InputError(
                f"{clip / 'target.json'}: field 'stages.positions_m' has no position for clip "
                f"frame {index} ({len(target.positions_m)} given)"
            )
        ok = np.isfinite(found)
        pix = scan.pixels(found)[ok]
        points.append(stripe_points_in_pipe(camera, pix, target.pipe_from_cam(index), radius))
    pts = np.concatenate(points) if points else np.zeros((0, 3))
    pts = pts[np.isfinite(pts).all(1)]
    if len(pts) < conf.min_points:
        raise InputError(
            f"{clip}: only {len(pts)} stripe points on the reference pipe in {len(points)} "
            f"frames (needs {conf.min_points})"
        )
    return calibrate_laser(pts, nominal, conf.fit_opening_angle), len(points)


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    nominal = read_laser(inputs["laser"])
    record: dict = {"nominal": laser_dict(nominal)}
    clip = inputs.get("clip")
    if clip is None or not conf.use_clip:
        shutil.copyfile(inputs["laser"], out_dir / RUN.laser)
        record.update(
            calibrated=False,
            reason="no calibration clip" if clip is None else "calibration switched off",
        )
        log.info("laser_calibrate: %s, the nominal laser is used", record["reason"])
    else:
        cal, frames = calibrate_from_clip(conf, Path(clip), read_camera(inputs["camera"]), nominal)
        write_laser(out_dir / RUN.laser, cal.laser)
        tilt = math.degrees(math.acos(float(np.clip(cal.laser.axis[2], -1, 1))))
        record.update(
            calibrated=True,
            frames=frames,
            points=cal.points,
            fitted=list(cal.fitted),
            rms_m=cal.rms_m,
            plane_tilt_deg=tilt,
            laser=laser_dict(cal.laser),
        )
        log.info(
            "laser_calibrate: baseline %.3f mm, pitch %.3f°, yaw %.3f° (rms %.3f mm, %d points)",
            1e3 * cal.laser.baseline_m,
            cal.laser.pitch_deg,
            cal.laser.yaw_deg,
            1e3 * cal.rms_m,
            cal.points,
        )
    write_json(out_dir / OUTPUTS[1], record)
    return out_dir / RUN.laser
