"""Stage: the rings placed by the poses, refitted square to the pipe, stacked into a
point cloud and a mesh; defects per ring (002: rings fitted, stacked, meshed).

Every usable ring is moved into the run frame by its camera's pose. The pipe's axis at
a frame is the line through the ring centres of the frames nearby (the centres of plane
cuts of a cylinder lie on its axis, whatever the cut's tilt); where they do not spread
along the pipe (a still probe) the laser axis stands in. Projected along that axis, a
ring of a round pipe is its true cross-section, so the circle (diameter) and ellipse
(ovality) fitted there do not read a tilted laser plane as ovality. Defects are runs of
the ring off the ellipse by more than `defect_threshold_m` (and `defect_sigmas` robust
sigmas of the ring's residuals), or without stripe
(ring_fit.defects_along_ring). The mesh joins consecutive rings, resampled at
`mesh_azimuths` azimuths about the pipe axis, by triangle strips (no faces across a
gap). Writes profiles.npz (RUN.profiles, the bench reads it), profile_defects.json,
dense.ply (the points) and mesh.ply.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from pydantic import Field

from formats.files import atomic_path, write_json
from formats.laser import read_laser
from formats.layout import RUN
from formats.names import frame_name
from formats.ply import write_mesh_ply

from .colmap_model import poses_by_name, read_model
from .laser_geometry import plane_basis
from .ring_fit import defects_along_ring, fit_circle, fit_ellipse
from .stage import Produced, RunFailed, StageConf

log = logging.getLogger(__name__)

NAME = "laser_surface"
INPUTS = {
    "profiles": Produced("profiles_cam.npz"),
    "sparse": Produced(RUN.sparse),
    "laser": Produced(RUN.laser),
}
OUTPUTS = (RUN.profiles, RUN.profile_defects, RUN.dense, RUN.mesh)


class Conf(StageConf):
    """min_usable: least share of frames with a usable ring, else the run fails;
    axis_window: frames either side whose ring centres give the pipe axis; min_axis_m:
    least spread of those centres along the pipe to trust their line."""

    min_usable: float = Field(0.5, ge=0, le=1)
    axis_window: int = Field(20, ge=1)
    min_axis_m: float = Field(0.001, gt=0)
    defect_threshold_m: float = Field(0.0002, gt=0)
    defect_sigmas: float = Field(4.0, ge=0)  # and at least this many robust sigmas of the ring
    defect_min_samples: int = Field(2, ge=1)
    mesh_azimuths: int = Field(360, ge=8)
    max_frame_gap: int = Field(3, ge=1)


confs = {"stacked-rings": Conf()}


def pipe_axes(centres: np.ndarray, fallback: np.ndarray, window: int, min_spread: float):
    """Unit axis (F, 3) per ring: the principal direction of the centres within ±window
    rings, pointing like `fallback` (F, 3); `fallback` where they spread too little."""
    axes = fallback.copy()
    for k in range(len(centres)):
        near = centres[max(0, k - window) : k + window + 1]
        near = near[np.isfinite(near).all(1)]
        if len(near) < 3:
            continue
        _, s, vt = np.linalg.svd(near - near.mean(0), full_matrices=False)
        if s[0] / np.sqrt(len(near)) * 2 < min_spread:
            continue
        a = vt[0] * np.sign(vt[0] @ fallback[k] or 1.0)
        axes[k] = a
    return axes


def ring_mesh_vertices(q: np.ndarray, h: np.ndarray, m: int, max_gap: float):
    """(m,) radius and axial offset at m azimuths from 2D points q (N, 2) about the
    centre and their axial offsets h (N,); NaN where the ring has a gap > max_gap rad."""
    psi = np.arctan2(q[:, 1], q[:, 0])
    order = np.argsort(psi)
    psi, rho, h = psi[order], np.hypot(q[order, 0], q[order, 1]), h[order]
    grid = np.linspace(-np.pi, np.pi, m, endpoint=False)
    r = np.interp(grid, psi, rho, period=2 * np.pi)
    z = np.interp(grid, psi, h, period=2 * np.pi)
    ext = np.concatenate([psi[-1:] - 2 * np.pi, psi, psi[:1] + 2 * np.pi])
    j = np.searchsorted(ext, grid)
    gap = ext[j] - ext[j - 1]
    r[gap > max_gap] = np.nan
    return grid, r, z


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    laser = read_laser(inputs["laser"])
    with np.load(inputs["profiles"]) as data:
        p = {k: data[k] for k in data.files}
    poses = poses_by_name(read_model(inputs["sparse"]))
    frames, offsets = p["frame"], p["offsets"]
    n_frames = len(frames)
    usable, reason = p["usable"].copy(), p["reason"].astype(object)
    world = np.full_like(p["points_cam"], np.nan)
    centre_world = np.full((n_frames, 3), np.nan)
    laser_axis_world = np.tile(laser.axis, (n_frames, 1))
    for k, f in enumerate(frames):
        pose = poses.get(frame_name(int(f)))
        if pose is None:
            usable[k], reason[k] = False, "no pose"
            continue
        sl = slice(offsets[k], offsets[k + 1])
        world[sl] = p["points_cam"][sl] @ pose[:3, :3].T + pose[:3, 3]
        laser_axis_world[k] = pose[:3, :3] @ laser.axis
        if usable[k]:
            centre_world[k] = pose[:3, :3] @ p["centre_cam"][k] + pose[:3, 3]
    axes = pipe_axes(
        np.where(usable[:, None], centre_world, np.nan),
        laser_axis_world,
        conf.axis_window,
        conf.min_axis_m,
    )
    diameter, ovality = np.full(n_frames, np.nan), np.full(n_frames, np.nan)
    scanned, n_angles = p["scanned"], int(p["n_angles"])
    defects, rings = [], []
    step = 2 * np.pi / n_angles
    for k in np.flatnonzero(usable):
        sl = slice(offsets[k], offsets[k + 1])
        pts, a = world[sl], axes[k]
        u1, u2 = plane_basis(a)
        d = pts - centre_world[k]
        q = np.column_stack([d @ u1, d @ u2])
        circle, ell = fit_circle(q), fit_ellipse(q)
        diameter[k], ovality[k] = circle.diameter, ell.ovality
        centre_world[k] = centre_world[k] + circle.centre[0] * u1 + circle.centre[1] * u2
        res = ell.residuals
        sigma = 1.4826 * float(np.median(np.abs(res - np.median(res))))
        found = defects_along_ring(
            p["angle_index"][sl],
            pts,
            res,
            n_angles,
            scanned,
            max(conf.defect_threshold_m, conf.defect_sigmas * sigma),
            conf.defect_min_samples,
            centre_world[k],
            circle.radius,
        )
        if found:
            defects.append({"frame": int(frames[k]), "defects": found})
        q0 = q - circle.centre
        grid, r, z = ring_mesh_vertices(q0, d @ a, conf.mesh_azimuths, 6 * step)
        verts = (
            centre_world[k]
            + (r * np.cos(grid))[:, None] * u1
            + (r * np.sin(grid))[:, None] * u2
            + z[:, None] * a
        )
        rings.append((int(frames[k]), verts))
    write_profiles(
        out_dir / RUN.profiles, p, usable, reason, world, diameter, ovality, centre_world, axes
    )
    write_json(
        out_dir / RUN.profile_defects,
        {
            "threshold_m": conf.defect_threshold_m,
            "min_samples": conf.defect_min_samples,
            "n_angles": n_angles,
            "frames": defects,
        },
    )
    good = world[np.isfinite(world).all(1)]
    write_mesh_ply(out_dir / RUN.dense, good, np.zeros((0, 3), np.int64))
    vertices, faces = strip_mesh(rings, conf.mesh_azimuths, conf.max_frame_gap)
    write_mesh_ply(out_dir / RUN.mesh, vertices, faces)
    n_ok = int(usable.sum())
    log.info(
        "laser_surface: %d of %d rings usable, median diameter %.3f mm, %d rings with defects",
        n_ok,
        n_frames,
        1e3 * float(np.nanmedian(diameter)) if n_ok else float("nan"),
        len(defects),
    )
    if n_ok < max(2, conf.min_usable * n_frames):
        raise RunFailed(
            f"only {n_ok} of {n_frames} frames have a usable laser ring "
            f"(needs {conf.min_usable:.0%}); reasons: {', '.join(sorted(set(reason) - {''}))}"
        )
    return out_dir / RUN.profiles


def strip_mesh(rings: list, m: int, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles joining consecutive rings (frame, (m, 3) with NaN rows)."""
    verts, faces, base = [], [], 0
    prev = None
    for frame, v in rings:
        ok = np.isfinite(v).all(1)
        index = np.full(m, -1)
        index[ok] = base + np.arange(ok.sum())
        verts.append(v[ok])
        base += int(ok.sum())
        if prev is not None and frame - prev[0] <= max_gap:
            a, b = prev[1], index
            i = np.arange(m)
            j = (i + 1) % m
            for tri in ((a[i], a[j], b[j]), (a[i], b[j], b[i])):
                t = np.stack(tri, 1)
                faces.append(t[(t >= 0).all(1)])
        prev = (frame, index)
    vertices = np.concatenate(verts) if verts else np.zeros((0, 3))
    tri = np.concatenate(faces) if faces else np.zeros((0, 3), np.int64)
    return vertices, tri


def write_profiles(path, p, usable, reason, world, diameter, ovality, centre, axes) -> None:
    """profiles.npz: the keys the bench reads, and the camera-frame fits beside them."""
    with atomic_path(path, keep_name=True) as tmp:
        np.savez_compressed(
            tmp,
            frame=p["frame"],
            usable=usable,
            reason=np.array([str(r) for r in reason], dtype=str),
            offsets=p["offsets"],
            pixels=p["pixels"],
            phi=p["phi"],
            angle_index=p["angle_index"],
            points_cam=p["points_cam"],
            points_world=world,
            diameter=diameter,
            ovality=ovality,
            centre_world=centre,
            axis_world=axes,
            diameter_plane=p["diameter_plane"],
            ovality_plane=p["ovality_plane"],
            n_angles=p["n_angles"],
        )
