"""Stage: each frame's ring triangulated into a cross-section in the camera frame (002).

Each stripe pixel's ray (the camera model of camera.json) meets the laser surface of the
calibrated laser.json (closed form: a plane for α = 180°, else a cone). The points are
fitted, in the plane square to the laser axis, by a robust circle and ellipse
(ring_fit): a first look at diameter and ovality; the placed rings are refitted square
to the pipe's axis by `laser_surface`. A frame whose stripe lights less than
`min_lit` of the scanned lines, or that cannot be fitted, is kept as an empty profile
with its reason. `profiles_cam.npz`: per frame `frame`, `usable`, `reason`, `offsets`
(F+1) into per point `pixels`, `phi`, `angle_index`, `points_cam`; per frame
`centre_cam` (F, 3), `diameter_plane`, `ovality_plane`, `rms_plane`; and `scanned` (K,).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from pydantic import Field

from formats.files import atomic_path, write_json
from formats.laser import read_laser
from formats.layout import RUN
from formats.observed import read_camera

from .laser_geometry import plane_basis, triangulate
from .ring_fit import fit_circle, fit_ellipse
from .stage import Produced, StageConf

log = logging.getLogger(__name__)

NAME = "laser_profiles"
INPUTS = {
    "rings": Produced("rings.npz"),
    "camera": Produced(RUN.camera),
    "laser": Produced(RUN.laser),
}
OUTPUTS = ("profiles_cam.npz", "profiles_cam.json")


class Conf(StageConf):
    """min_lit: least share of the scanned lines with a stripe for a usable frame;
    max_range_m: points farther than this from the camera are dropped (a ray nearly in
    the laser plane); max_departure: points farther from the ring's robust ellipse than
    this share of its radius are stray light, not wall — a ghost of the stripe on a
    glossy wall, or light seen through a hole where the stripe itself is missing — and
    are dropped before the fits are made again (10 %: 4 mm in an 80 mm pipe, deeper than
    the dents and wall thicknesses a profiler measures; 0 keeps every point)."""

    min_lit: float = Field(0.3, ge=0, le=1)
    max_range_m: float = Field(2.0, gt=0)
    max_departure: float = Field(0.1, ge=0)


confs = {"plane-fit": Conf()}


def frame_profile(camera, laser, pixels, conf: Conf):
    """Camera-frame points (N, 3) of valid stripe pixels, their mask, and the fits."""
    pts = triangulate(camera, laser, pixels)
    ok = np.isfinite(pts).all(1) & (np.linalg.norm(np.nan_to_num(pts), axis=1) < conf.max_range_m)
    return pts, ok


def ring_fits(q: np.ndarray, max_departure: float):
    """Circle and ellipse of a ring's points q (N, 2) in the laser plane, fitted again
    without the points departing from the first ellipse by more than `max_departure` ×
    its radius (0: all kept); returns them and the mask of the points kept."""
    circle, ell = fit_circle(q), fit_ellipse(q)
    keep = np.ones(len(q), bool)
    if max_departure > 0:
        keep = np.abs(ell.residuals) <= max_departure * circle.radius
        if not keep.all():
            circle, ell = fit_circle(q[keep]), fit_ellipse(q[keep])
    return circle, ell, keep


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    camera = read_camera(inputs["camera"])
    laser = read_laser(inputs["laser"])
    with np.load(inputs["rings"]) as data:
        rings = {k: data[k] for k in data.files}
    frames, phi, scanned = rings["frame"], rings["phi"], rings["scanned"]
    n_scanned = max(int(scanned.sum()), 1)
    e1, e2 = plane_basis(laser.axis)
    keys = ("pixels", "phi", "angle_index", "points_cam")
    per_point: dict[str, list] = {k: [] for k in keys}
    offsets, usable, reason = [0], [], []
    centre, diameter, ovality, rms, stray = [], [], [], [], []
    for k in range(len(frames)):
        pix = rings["pixels"][k].astype(float)
        lit = np.isfinite(pix).all(1)
        pts, ok = frame_profile(camera, laser, pix[lit], conf)
        idx = np.flatnonzero(lit)[ok]
        pts = pts[ok]
        why = ""
        if len(idx) < conf.min_lit * n_scanned:
            why = "no stripe" if len(idx) == 0 else f"stripe on {len(idx)} of {n_scanned} lines"
        c3, dia, ov, r = np.full(3, np.nan), np.nan, np.nan, np.nan
        if not why:
            q = np.column_stack([(pts - laser.apex) @ e1, (pts - laser.apex) @ e2])
            try:
                circle, ell, keep = ring_fits(q, conf.max_departure)
            except (ValueError, np.linalg.LinAlgError) as exc:
                why = f"fit failed ({exc})"
            else:
                stray.append(int((~keep).sum()))
                idx, pts = idx[keep], pts[keep]
                c3 = laser.apex + circle.centre[0] * e1 + circle.centre[1] * e2
                dia, ov, r = circle.diameter, ell.ovality, circle.rms
        if why:
            idx, pts = idx[:0], pts[:0]
            stray.append(0)
        per_point["pixels"].append(pix[idx])
        per_point["phi"].append(phi[idx])
        per_point["angle_index"].append(idx)
        per_point["points_cam"].append(pts)
        offsets.append(offsets[-1] + len(idx))
        usable.append(not why)
        reason.append(why)
        centre.append(c3)
        diameter.append(dia)
        ovality.append(ov)
        rms.append(r)
    path = out_dir / OUTPUTS[0]
    with atomic_path(path, keep_name=True) as tmp:
        np.savez_compressed(
            tmp,
            frame=frames,
            usable=np.array(usable, bool),
            reason=np.array(reason, dtype=str),
            offsets=np.array(offsets, np.int64),
            pixels=np.concatenate(per_point["pixels"]).reshape(-1, 2),
            phi=np.concatenate(per_point["phi"]),
            angle_index=np.concatenate(per_point["angle_index"]).astype(np.int64),
            points_cam=np.concatenate(per_point["points_cam"]).reshape(-1, 3),
            centre_cam=np.array(centre).reshape(-1, 3),
            diameter_plane=np.array(diameter),
            ovality_plane=np.array(ovality),
            rms_plane=np.array(rms),
            stray=np.array(stray, np.int64),
            scanned=scanned,
            n_angles=np.int64(len(phi)),
        )
    n_ok = int(np.sum(usable))
    write_json(
        out_dir / OUTPUTS[1],
        {
            "frames": len(frames),
            "usable": n_ok,
            "diameter_plane_median_m": float(np.nanmedian(diameter)) if n_ok else None,
            "reasons": sorted({r for r in reason if r}),
            "stray_points": int(np.sum(stray)),
        },
    )
    log.info("laser_profiles: %d of %d frames usable", n_ok, len(frames))
    return path
