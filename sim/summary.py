"""One-line descriptions of scenes and datasets, for the command line."""

from __future__ import annotations

import json
from pathlib import Path

from .motion import frame_count
from .spec import Spec


def scene_line(spec: Spec) -> str:
    p, cam = spec.pipe, spec.probe.camera
    size = (
        f"{p.diameter * 1e3:g} mm"
        if p.section == "round"
        else (f"{p.width * 1e3:g}x{p.height * 1e3:g} mm")
    )
    kinds = sorted({s.type for s in p.segments} - {"straight"})
    shape = f"{p.section} {size}" + (f" with {', '.join(kinds)}s" if kinds else "")
    n = (
        frame_count(spec)
        if spec.motion.kind == "steps"
        else int(spec.motion.total_duration() * cam.frame_rate)
    )
    return (
        f"{spec.name:<16} {shape}, {p.length() * 1e3:g} mm {spec.wall.material}; "
        f"{cam.model} {cam.width}x{cam.height} @ {cam.frame_rate:g} Hz, {n} frames — "
        f"{spec.description}"
    )


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def _human(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


WHAT = {
    "video.mp4": "H.264 video of the probe camera",
    "camera.json": "COLMAP camera model (observed: nominal; truth: as rendered)",
    "inspection.json": "nominal pipe shape and size, frame rate, probe",
    "trajectory.tum": "world_from_cam of every frame",
    "model": "the true cameras and poses as a COLMAP model",
    "surface.ply": "inner wall mesh with defects, metres",
    "water.ply": "water surface",
    "atlas.png": "wall albedo in (s, θ)",
    "atlas.json": "the atlas pixel mapping",
    "centreline.json": "centreline samples with the θ = 0 direction",
    "defects.json": "defects, deposits, water, leaves",
    "exposure.json": "auto-exposure factor of every frame",
    "depth": "per-frame distance along each pixel ray",
    "laser.json": "laser ring geometry (observed: nominal; truth: as rendered)",
    "steps.json": "the stepping robot's position of every frame",
    "calibration": "clips filmed before the inspection (a checkerboard; a laser's reference pipe)",
    "stripes": "per frame, the lit laser curve on the wall and in the image",
}


def dataset_lines(root: Path) -> list[str]:
    """What a dataset holds: each file or folder of observed/ and truth/ with its size."""
    meta = json.loads((root / "metadata.json").read_text())
    lines = [f"scene {meta['name']}, seed {meta['seed']}, {meta['duration_s']:.2f} s of video"]
    for part in ("observed", "truth"):
        for entry in sorted((root / part).iterdir()):
            name = f"{part}/{entry.name}" + ("/" if entry.is_dir() else "")
            lines.append(f"{name:<26} {_human(_size(entry)):>9}  {WHAT.get(entry.name, '')}")
    return lines
