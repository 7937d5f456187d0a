"""What a render will need, estimated before anything is built, and the refusals of a
spec that would not fit: more frames than a sane limit, or a wall atlas larger than the
machine's memory (before this check, 200,000 frames started rendering and a huge atlas
ended in a MemoryError traceback)."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

from .centreline import build_centreline
from .geometry import atlas_grid
from .motion import frame_count
from .spec import Spec, SpecError

log = logging.getLogger(__name__)

MAX_FRAMES = 100_000  # 55 min of 30 Hz video; at a second a frame, more than a day
# Peak memory per wall-atlas pixel while the wall is built (albedo, relief, roughness
# and their noise layers): 87 B measured on `tiny` (cement, rich) from 1.6 to 6.4 Mpx.
ATLAS_BYTES_PER_PX = 100
MEMORY_SHARE = 0.8  # of the machine's physical memory


@dataclass(frozen=True)
class RenderBudget:
    frames: int  # the video's frames (after render.frames)
    atlas_px: tuple[int, int]  # width (around), height (along)
    atlas_bytes: float  # estimated peak while building the wall

    @property
    def atlas_megapixels(self) -> float:
        return self.atlas_px[0] * self.atlas_px[1] / 1e6


def physical_memory() -> int | None:
    """Bytes of physical memory, None where the system does not say."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def estimate(spec: Spec) -> RenderBudget:
    grid = atlas_grid(spec, build_centreline(spec.pipe))
    frames = frame_count(spec)
    if spec.render.frames is not None:
        frames = min(frames, spec.render.frames)
    pixels = grid.width_px * grid.height_px
    return RenderBudget(frames, (grid.width_px, grid.height_px), pixels * ATLAS_BYTES_PER_PX)


def check_budget(spec: Spec, memory: int | None = None) -> RenderBudget:
    """The estimate, or SpecError (one line, naming the field) where the render would
    need more frames than MAX_FRAMES or more memory than MEMORY_SHARE of `memory`
    (default: this machine's)."""
    budget = estimate(spec)
    if budget.frames > MAX_FRAMES:
        why = (
            "motion.steps"
            if spec.motion.kind == "steps"
            else f"motion over {spec.motion.total_duration():.4g} s at probe.camera.frame_rate "
            f"{spec.probe.camera.frame_rate:g} Hz"
        )
        raise SpecError(
            f"{spec.name}: {budget.frames} frames ({why}) is more than the limit of "
            f"{MAX_FRAMES}; render fewer with --frames N (render.frames) or shorten the motion"
        )
    memory = physical_memory() if memory is None else memory
    if memory is not None and budget.atlas_bytes > MEMORY_SHARE * memory:
        w, h = budget.atlas_px
        raise SpecError(
            f"{spec.name}: wall.atlas_resolution {spec.wall.atlas_resolution / 1e3:g} px/mm "
            f"makes a {w} x {h} px wall atlas ({budget.atlas_megapixels:.0f} Mpx, about "
            f"{budget.atlas_bytes / 1e9:.0f} GB to build), more than this machine's "
            f"{memory / 1e9:.0f} GB allow; lower wall.atlas_resolution"
        )
    log.info(
        "render budget: %d frames, wall atlas %d x %d px (about %.1f GB to build)",
        budget.frames,
        *budget.atlas_px,
        budget.atlas_bytes / 1e9,
    )
    return budget
