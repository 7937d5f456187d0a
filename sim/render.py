"""Render a scene spec into a dataset folder, resumably and atomically.

Frames are rendered into `<out>.partial/frames/` (lossless PNG plus the exposure each was
taken with); an interrupted render started again with the same spec picks up where it
stopped. When every frame is there the video is encoded, metadata.json is written last,
and the partial folder is renamed onto `<out>`.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from formats.board import BOARD, write_board
from formats.board import CLIP as BOARD_CLIP
from formats.errors import BoreBenchError
from formats.files import write_json, write_npy, write_text
from formats.images import read_png, write_png
from formats.laser import write_stripe
from formats.layout import DATASET
from formats.names import frame_name
from formats.threads import hold_libraries, ordered_map
from formats.versions import versions
from formats.video import write_video

from .board_clip import VIEWS, board_texture, board_views, clip_board, paper_corners
from .budget import RenderBudget, check_budget
from .calibration import CLIP, TARGET, reference_spec, target_json
from .camera_models import pixel_rays
from .centreline import build_centreline
from .dataset import write_observed_static, write_truth_static
from .denoise import check_denoiser
from .imaging import (
    AutoExposure,
    expose,
    highlight_factor,
    metering_weights,
    to_uint8,
    vignetting_map,
)
from .laser import stripe_azimuths
from .motion import check_clearance, frame_times, make_trajectory
from .scene import SceneModel, build_scene_model
from .seeding import stream, stream_seed
from .spec import Spec
from .variant import select_variant

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


class DatasetExistsError(BoreBenchError):
    """The output folder exists and --overwrite was not given."""


@dataclass
class RenderResult:
    path: Path
    frames: int
    render_seconds: float
    variant: str
    spec_hash: str


def check_output(out: Path, overwrite: bool) -> None:
    """Refuse to replace an existing dataset unless asked to."""
    if Path(out).exists() and not overwrite:
        raise DatasetExistsError(f"{out}: already exists (use --overwrite to replace it)")


@contextmanager
def interrupt_as_such() -> Iterator[None]:
    """Ctrl-C (or SIGTERM, which the CLI turns into it) arriving while Mitsuba runs Python
    inside a Dr.Jit custom operation comes out as that operation's RuntimeError; give it
    back as the KeyboardInterrupt it is, so it ends the render as an interrupt does."""
    try:
        yield
    except RuntimeError as exc:
        cause: BaseException | None = exc
        while cause is not None:
            if isinstance(cause, KeyboardInterrupt):
                raise KeyboardInterrupt(str(cause)) from None
            cause = cause.__cause__ or cause.__context__
        raise


def check_render(spec: Spec) -> RenderBudget:
    """The refusals of a spec before anything is built: too many frames, too large an
    atlas, a denoiser that is not installed (each one line naming the field)."""
    budget = check_budget(spec)
    check_denoiser(spec.render.denoise)
    return budget


def _prepare_partial(out: Path, spec_hash: str, overwrite: bool) -> Path:
    check_output(out, overwrite)
    partial = out.with_name(out.name + ".partial")
    marker = partial / ".spec_hash"
    if partial.exists() and (not marker.exists() or marker.read_text().strip() != spec_hash):
        log.info("discarding %s: it belongs to another spec", partial)
        shutil.rmtree(partial)
    if partial.exists():
        log.info("resuming %s", partial)
    partial.mkdir(parents=True, exist_ok=True)
    write_text(marker, spec_hash + "\n")
    return partial


class FrameRenderer:
    """Renders frame k of a scene model into an 8-bit image, with exposure state."""

    def __init__(self, model: SceneModel, times: np.ndarray) -> None:
        from .mitsuba_scene import MitsubaScene

        self.model = model
        self.times = times
        self.cam = model.spec.probe.camera
        self.mitsuba = MitsubaScene(model)
        _, self.valid = pixel_rays(model.camera)
        self.vignetting = vignetting_map(model.camera, self.cam.vignetting)
        # The signal at exposure factor 1 per unit radiance, applied in place.
        self.unit_gain = (self.vignetting * (self.cam.shutter * self.cam.gain))[..., None]
        self.unit_gain = self.unit_gain.astype(np.float32)
        self.metering = metering_weights(model.camera) * self.valid
        self.ae = AutoExposure(self.cam.ae_target, self.cam.ae_time)

    def poses(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = self.times[k]
        half = self.cam.shutter / 2 if self.cam.motion_blur else 0.0
        p = self.model.trajectory.world_from_cam(np.array([t - half, t, t + half]))
        return p[0], p[1], p[2]

    def render(self, k: int) -> tuple[np.ndarray, float]:
        spec = self.model.spec
        p_open, p_mid, p_close = self.poses(k)
        s_cam = float(self.model.trajectory.s(self.times[k]))
        self.mitsuba.set_frame(p_open, p_close, p_mid, s_cam)
        radiance = self.mitsuba.render(
            stream_seed(spec.seed, "render", k), stream_seed(spec.seed, "laser", k)
        )
        at_unit = np.multiply(radiance, self.unit_gain, out=radiance)
        factor = 1.0
        if self.cam.auto_exposure:
            factor = self.ae.update(at_unit, self.metering, 1.0 / self.cam.frame_rate)
        rng = stream(spec.seed, "noise", k)
        return sensor_image(at_unit, factor, self.cam, self.valid, rng), factor


# The sensor's work is done on this many bands of rows, each with its own noise stream
# spawned from the frame's: the bands run in parallel (NumPy lets go of the GIL) and the
# image is the same at any thread count. On one thread a 3840 × 1920 frame's noise and
# coding took 1.0-1.9 s; on two, with the coding table, 0.5-0.9 s.
SENSOR_BANDS = 8


def sensor_image(at_unit, factor: float, cam, valid: np.ndarray, rng) -> np.ndarray:
    """The 8-bit frame from the signal at exposure factor 1 (noise, sRGB, image circle)."""
    height = at_unit.shape[0]
    edges = np.linspace(0, height, SENSOR_BANDS + 1).astype(int)
    streams = rng.spawn(SENSOR_BANDS)
    image = np.empty(at_unit.shape, np.uint8)

    def band(i: int) -> None:
        rows = slice(edges[i], edges[i + 1])
        linear = expose(
            at_unit[rows],
            factor=factor,
            noise=cam.noise,
            full_well=cam.full_well,
            read_noise=cam.read_noise,
            rng=streams[i],
        )
        image[rows] = to_uint8(linear)
        image[rows][~valid[rows]] = 0

    for _ in ordered_map(band, range(SENSOR_BANDS)):
        pass
    return image


def render_dataset(
    spec: Spec,
    out: Path,
    *,
    source: dict[str, Any] | None = None,
    overwrite: bool = False,
    variant: str | None = None,
    progress: Progress | None = None,
) -> RenderResult:
    """Render `spec` into the dataset folder `out` (see DESIGN.md for its layout)."""
    out = Path(out)
    spec_hash = spec.spec_hash()
    # Refusals first (no variant, too many frames, too large an atlas): nothing written.
    variant = select_variant(variant)
    check_render(spec)
    hold_libraries("drjit", "cv2")
    partial = _prepare_partial(out, spec_hash, overwrite)
    t0 = time.perf_counter()
    times = frame_times(spec)
    # Refuse an impossible path before spending time on textures.
    check_clearance(spec, make_trajectory(spec, build_centreline(spec.pipe)), times)
    model = build_scene_model(spec)
    poses = model.trajectory.world_from_cam(times)
    write_observed_static(partial, model, len(times))
    write_truth_static(partial, model, times, poses)
    setup_seconds = time.perf_counter() - t0

    frames_dir = partial / "frames"
    frames_dir.mkdir(exist_ok=True)
    renderer = FrameRenderer(model, times)
    factors = []
    t1 = time.perf_counter()
    rendered = 0
    for k in range(len(times)):
        png, ae_file = frames_dir / frame_name(k), frames_dir / frame_name(k, ".exposure")
        if png.exists() and ae_file.exists():
            factor = float(ae_file.read_text())
            renderer.ae.factor = factor  # carry the exposure loop across a resume
        else:
            with interrupt_as_such():
                image, factor = renderer.render(k)
            write_png(png, image)
            write_text(ae_file, f"{factor!r}\n")
            rendered += 1
        depth_file = partial / DATASET.truth / DATASET.depth / frame_name(k, ".npy")
        if spec.render.depth and not depth_file.exists():
            write_npy(depth_file, renderer.mitsuba.depth(poses[k]))
        stripe_file = partial / DATASET.truth / DATASET.stripes / frame_name(k, ".npz")
        if spec.probe.laser is not None and not stripe_file.exists():
            write_stripe(stripe_file, **renderer.mitsuba.stripe(poses[k], stripe_azimuths()))
        factors.append(factor)
        if progress:
            progress(k + 1, len(times))
    render_seconds = time.perf_counter() - t1

    frame_paths = [frames_dir / frame_name(k) for k in range(len(times))]
    n = write_video(
        partial / DATASET.observed / DATASET.video,
        (read_png(p) for p in frame_paths),
        spec.probe.camera.frame_rate,
    )
    write_json(partial / DATASET.truth / DATASET.exposure, {"frame_factor": factors})
    laser = spec.probe.laser
    clip = partial / DATASET.observed / DATASET.calibration / CLIP / TARGET
    if laser is not None and laser.calibration is not None and not clip.exists():
        render_calibration(spec, partial)
    board = partial / DATASET.observed / DATASET.calibration / BOARD_CLIP / BOARD
    if spec.probe.camera.calibration_clip is not None and not board.exists():
        render_board_clip(spec, model.camera, partial)
    write_json(
        partial / DATASET.metadata,
        {
            "name": spec.name,
            "description": spec.description,
            "seed": spec.seed,
            "spec_hash": spec_hash,
            "variant": variant,
            "versions": versions("mitsuba", "drjit", "numpy", "pycolmap"),
            "frames": n,
            "frame_rate_hz": spec.probe.camera.frame_rate,
            "duration_s": n / spec.probe.camera.frame_rate,
            "spec": source,
            "resolved": json.loads(spec.model_dump_json()),
            # Timings and date vary between runs; everything else is determined by the spec.
            "timings": {
                "setup_s": setup_seconds,
                "render_s": render_seconds,
                "frames_rendered_now": rendered,
                "render_s_per_frame": render_seconds / max(rendered, 1),
            },
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
        },
    )
    shutil.rmtree(frames_dir)
    _publish(partial, out)
    log.info("dataset %s: %d frames", out, n)
    return RenderResult(out, n, render_seconds, variant, spec_hash)


def _publish(partial: Path, out: Path) -> None:
    """Move the finished partial folder onto `out`, replacing an old one only at the end."""
    (partial / ".spec_hash").unlink()
    old = None
    if out.exists():
        old = out.with_name(out.name + f".old-{int(time.time())}")
        out.rename(old)
    partial.rename(out)
    if old is not None:
        shutil.rmtree(old)


def render_calibration(spec: Spec, root: Path) -> None:
    """Render the clip into root/observed/calibration/laser/ (video.mp4, target.json)."""
    ref = reference_spec(spec)
    model = build_scene_model(ref)
    times = frame_times(ref)
    renderer = FrameRenderer(model, times)
    out = root / DATASET.observed / DATASET.calibration / CLIP
    frames = (renderer.render(k)[0] for k in range(len(times)))
    write_video(out / DATASET.video, frames, ref.probe.camera.frame_rate)
    positions = ref.motion.start + np.arange(len(times)) * ref.motion.step
    write_json(out / TARGET, target_json(ref, positions))
    log.info(
        "laser calibration clip: %d frames in a %.4g mm pipe", len(times), ref.pipe.diameter * 1e3
    )


def render_board_clip(spec: Spec, camera, root: Path) -> None:
    """Render the checkerboard clip into root/observed/calibration/checkerboard/ (video.mp4,
    board.json) and its views into root/truth/calibration/checkerboard/views.json."""
    from .mitsuba_scene import BoardScene

    cam = spec.probe.camera
    clip = cam.calibration_clip
    board = clip_board(clip)
    views = board_views(camera, clip, stream(spec.seed, "checkerboard"))
    scene = BoardScene(spec, camera, board_texture(board), paper_corners(board))
    _, valid = pixel_rays(camera)
    vignetting = vignetting_map(camera, cam.vignetting)[..., None]

    def frames():
        for k, view in enumerate(views):
            radiance = scene.render(view, stream_seed(spec.seed, "checkerboard-render", k))
            at_unit = radiance * (cam.shutter * cam.gain) * vignetting
            factor = highlight_factor(at_unit, valid)
            rng = stream(spec.seed, "checkerboard-noise", k)
            yield sensor_image(at_unit, factor, cam, valid, rng)

    out = root / DATASET.observed / DATASET.calibration / BOARD_CLIP
    write_video(out / DATASET.video, frames(), cam.frame_rate)
    write_board(out / BOARD, board)
    write_json(
        root / DATASET.truth / DATASET.calibration / BOARD_CLIP / VIEWS,
        {"frame": "camera (OpenCV axes)", "cam_from_board": views.tolist()},
    )
    log.info("checkerboard clip: %d views of a %d x %d board", len(views), *clip.inner_corners)
