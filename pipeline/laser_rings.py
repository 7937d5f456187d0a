"""Stage: the laser ring of every video frame, by a radial line scan (002).

Lines run from the principal point to every point of the largest inscribed circle
(002's circle A, one line per scan angle); on each the red stripe's sub-pixel peak is
found inside the band where the laser (laser.json as calibrated, else nominal) meets a
wall of the nominal size (inspection.json) give or take `band`; see
laser_geometry.extract_ring for how saturation and ghost reflections are handled.
`rings.npz`: `frame` (F,), `phi` (K,) scan angles, `radius` (F, K) along each line in
pixels (NaN: no stripe), `pixels` (F, K, 2) COLMAP pixels, `origin` (2,), `scanned`
(K,) the lines whose band lies inside the image.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from pydantic import Field

from formats.errors import InputError
from formats.files import atomic_path, write_json
from formats.laser import read_laser
from formats.layout import DATASET, RUN
from formats.observed import read_camera, read_inspection
from formats.threads import held_to

from .laser_geometry import RingConf, scan_for
from .laser_video import video_rings
from .stage import Observed, Produced, StageConf

log = logging.getLogger(__name__)

NAME = "laser_rings"
INPUTS = {
    "video": Observed(DATASET.video),
    "camera": Produced(RUN.camera),
    "inspection": Observed(DATASET.inspection),
    "laser": Produced(RUN.laser),
}
OUTPUTS = ("rings.npz", "rings.json")


class Conf(StageConf):
    """n_angles: scan lines (002: one per point of circle A); step_px: sample spacing
    along a line; band: the wall's distance from the laser axis the stripe is searched
    for, as fractions of the nominal radius; the rest as laser_geometry.RingConf."""

    n_angles: int = Field(1440, ge=16)
    step_px: float = Field(0.5, gt=0, le=2)
    band: tuple[float, float] = (0.75, 1.3)
    margin_px: float = Field(3.0, ge=0)
    weights: tuple[float, float, float] = (1.0, -0.5, -0.5)
    min_contrast: float = Field(12.0, gt=0)
    relative: float = Field(0.35, ge=0, le=1)
    window_px: float = Field(5.0, gt=0)
    max_width_px: float = Field(8.0, gt=0)
    gate_px: float = Field(2.5, gt=0)
    neighbours: int = Field(6, ge=0)
    smooth_lines: int = Field(7, ge=0)
    smooth_px: float = Field(1.0, gt=0)
    vote_ratio: float = Field(0.5, ge=0, le=1)
    vote_lines: int = Field(90, ge=1)
    blur_px: float = Field(1.5, ge=0)
    bias_lines: int = Field(15, ge=1)
    edge_ratio: float = Field(0.3, ge=0, lt=1)
    threads: int = Field(2, ge=1)

    def ring(self) -> RingConf:
        keys = RingConf.__dataclass_fields__
        return RingConf(**{k: getattr(self, k) for k in keys})


confs = {"radial-scan": Conf(), "radial-scan-coarse": Conf(n_angles=720, step_px=1.0)}


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    camera = read_camera(inputs["camera"])
    laser = read_laser(inputs["laser"])
    insp = read_inspection(inputs["inspection"])
    if insp.section != "round":
        raise InputError(f"{inputs['inspection']}: the laser profiler needs a round section")
    scan = scan_for(
        camera, laser, insp.diameter / 2, conf.n_angles, conf.step_px, conf.band, conf.margin_px
    )
    frames, radii = [], []
    for index, radius in video_rings(inputs["video"], scan, conf.ring(), held_to(conf.threads)):
        frames.append(index)
        radii.append(radius.astype(np.float32))
    if not frames:
        raise InputError(f"{inputs['video']}: no frames could be decoded")
    radius = np.stack(radii)
    pixels = np.stack([scan.pixels(r.astype(float)) for r in radius]).astype(np.float32)
    path = out_dir / OUTPUTS[0]
    with atomic_path(path, keep_name=True) as tmp:
        np.savez_compressed(
            tmp,
            frame=np.asarray(frames, np.int64),
            phi=scan.phi,
            radius=radius,
            pixels=pixels,
            origin=scan.origin,
            scanned=scan.scanned,
        )
    lit = np.isfinite(radius).mean(1)
    write_json(
        out_dir / OUTPUTS[1],
        {
            "frames": len(frames),
            "n_angles": conf.n_angles,
            "origin_px": scan.origin.tolist(),
            "band_px": [float(scan.radii[0]), float(scan.radii[-1])],
            "scanned_fraction": float(scan.scanned.mean()),
            "lit_fraction_median": float(np.median(lit)),
        },
    )
    log.info(
        "laser_rings: %d frames, median %.0f %% of lines lit", len(frames), 100 * np.median(lit)
    )
    return path
