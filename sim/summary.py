"""One-line descriptions of scenes and datasets, for the command line."""

from __future__ import annotations

import json
from pathlib import Path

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
    n = int(spec.motion.total_duration() * cam.frame_rate)
    return (
        f"{spec.name:<16} {shape}, {p.length() * 1e3:g} mm {spec.wall.material}; "
        f"{cam.model} {cam.width}x{cam.height} @ {cam.frame_rate:g} Hz, {n} frames — "
        f"{spec.description}"
    )


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def dataset_lines(root: Path) -> list[str]:
    """What a dataset holds: each top-level file or folder with its size."""
    meta = json.loads((root / "metadata.json").read_text())
    lines = [f"scene {meta['name']}, seed {meta['seed']}, {meta['duration_s']:.2f} s of video"]
    for part in ("observed", "truth"):
        for entry in sorted((root / part).iterdir()):
            size = _size(entry) if entry.is_dir() else entry.stat().st_size
            kind = "/" if entry.is_dir() else ""
            lines.append(f"{part}/{entry.name}{kind:<2} {size / 1e6:9.2f} MB")
    lines.append(f"metadata.json   {(root / 'metadata.json').stat().st_size / 1e3:9.1f} kB")
    return lines
