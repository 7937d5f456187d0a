"""Stage: frames at an interval from the inspection video, optionally without blurred ones.

000 extracts 1-3 frames per second from smooth video and 5-10 from shaky video; a
videoscope pushed by hand needs denser frames still. Frames keep their video index as
name (formats.names), so they match any truth by name. A mask of pixels that are never
lit (outside a fisheye's image circle) is written beside them.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import Field, model_validator

from formats.errors import InputError
from formats.files import write_json
from formats.images import write_png
from formats.layout import DATASET, RUN
from formats.names import frame_name
from formats.threads import ordered_map
from formats.video import frame_rate, read_frames

from .stage import Observed, StageConf

log = logging.getLogger(__name__)

NAME = "frames"
INPUTS = {"video": Observed(DATASET.video)}
OUTPUTS = (RUN.frames, RUN.frames_record, RUN.frames_mask)


class Conf(StageConf):
    """`stride`: every n-th video frame; `per_second`: that many per second instead.
    `keyframes`: "interval" keeps every frame at that interval; "motion" takes the
    interval's frames as candidates and keeps one where the wall has moved `motion_px`
    (the median displacement of tracked corners, in pixels) since the last kept frame, or
    where fewer than `min_tracked` of its corners could still be followed: a probe that
    pauses or creeps gives fewer frames, one pushed fast or shaken no fewer than needed."""

    stride: int | None = Field(None, ge=1)
    per_second: float | None = Field(None, gt=0)
    keyframes: Literal["interval", "motion"] = "interval"
    motion_px: float = Field(12.0, gt=0)
    min_tracked: float = Field(0.5, gt=0, le=1)
    drop_blurred: bool = False
    blur_ratio: float = Field(0.5, gt=0, le=1)

    @model_validator(mode="after")
    def _one_interval(self) -> Conf:
        if (self.stride is None) == (self.per_second is None):
            raise ValueError("give exactly one of stride and per_second")
        return self


confs = {
    "videoscope": Conf(per_second=15.0),
    "videoscope-shaky": Conf(per_second=30.0, drop_blurred=True),
    # 360° video: candidates at 10 per second, one kept each 12 px of apparent motion.
    # On 000's four presets that keeps the rates 000 extracted (the wells 1 per second, the
    # reducer 2, the drain 10: 39, 25, 60 and 125 of as many video frames, 2026-12-24),
    # where a fixed 1 per second left the drain 13 panoramas, none of which registered.
    "smooth-360": Conf(per_second=10.0, keyframes="motion", motion_px=12.0),
    "shaky-360": Conf(per_second=8.0, drop_blurred=True),
}


def sharpness(image: np.ndarray) -> float:
    """Variance of the Laplacian of the grey image: low for blurred frames."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return float(cv2.Laplacian(grey, cv2.CV_32F).var())


def keep_sharp(values: np.ndarray, ratio: float, window: int = 5) -> np.ndarray:
    """Keep frames at least `ratio` as sharp as the median of their neighbours."""
    keep = np.ones(len(values), bool)
    for i in range(len(values)):
        lo, hi = max(0, i - window), min(len(values), i + window + 1)
        keep[i] = values[i] >= ratio * np.median(values[lo:hi])
    return keep


def frame_stride(conf: Conf, rate: float) -> int:
    if conf.per_second:
        return max(1, int(round(rate / conf.per_second)))
    return conf.stride


def apparent_motion(corners: np.ndarray, before: np.ndarray, after: np.ndarray):
    """Median displacement (px) of `corners` of grey image `before` tracked into `after`
    (pyramidal Lucas-Kanade), and the share of them tracked."""
    if len(corners) == 0:
        return 0.0, 0.0
    moved, status, _ = cv2.calcOpticalFlowPyrLK(
        before, after, corners, None, winSize=(21, 21), maxLevel=3
    )
    ok = status.ravel() == 1
    if not ok.any():
        return 0.0, 0.0
    shift = np.linalg.norm((moved - corners).reshape(-1, 2)[ok], axis=1)
    return float(np.median(shift)), float(ok.mean())


def track_corners(grey: np.ndarray) -> np.ndarray:
    """Corners worth tracking in a grey image (Shi-Tomasi, at most 300, 8 px apart)."""
    found = cv2.goodFeaturesToTrack(grey, 300, 0.01, 8)
    return np.zeros((0, 1, 2), np.float32) if found is None else found


def motion_keyframes(frames, conf: Conf):
    """The frames (index, t, image) to keep of `frames`, in order (see Conf): the first,
    then each one the wall has moved conf.motion_px from the last kept, and the last."""
    last = key = corners = None
    for frame in frames:
        grey = cv2.cvtColor(frame[2], cv2.COLOR_RGB2GRAY)
        if key is not None:
            shift, tracked = apparent_motion(corners, key, grey)
            if shift < conf.motion_px and tracked >= conf.min_tracked:
                last = frame
                continue
        yield frame
        key, corners, last = grey, track_corners(grey), None
    if last is not None:
        yield last  # the end of the inspection, however little it moved


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    video = inputs["video"]
    frames_dir = Path(out_dir) / RUN.frames
    shutil.rmtree(frames_dir, ignore_errors=True)  # an earlier run with another conf
    frames_dir.mkdir(parents=True)
    rate = frame_rate(video)
    stride = frame_stride(conf, rate)

    def extract(frame) -> tuple[dict, np.ndarray]:
        index, t, image = frame
        name = frame_name(index)
        write_png(frames_dir / name, image)
        time_s = t if t is not None else index / rate
        record = {"name": name, "index": index, "time_s": time_s, "sharpness": sharpness(image)}
        return record, image.max(axis=2) > 8

    # Encoding on every core (it releases the GIL), in video order.
    records, lit = [], None
    frames = read_frames(video, stride)
    if conf.keyframes == "motion":
        frames = motion_keyframes(frames, conf)
    for record, seen in ordered_map(extract, frames):
        records.append(record)
        lit = seen if lit is None else lit | seen
    if not records:
        raise InputError(f"{video}: no frames could be decoded")
    values = np.array([r["sharpness"] for r in records])
    keep = keep_sharp(values, conf.blur_ratio) if conf.drop_blurred else np.ones(len(values), bool)
    for r, k in zip(records, keep, strict=True):
        r["kept"] = bool(k)
        if not k:
            (frames_dir / r["name"]).unlink()
    # Pixels never lit in any frame lie outside the image (e.g. a fisheye's image circle).
    write_png(Path(out_dir) / RUN.frames_mask, (lit * 255).astype(np.uint8))
    write_json(
        Path(out_dir) / RUN.frames_record,
        {
            "video": str(video),
            "frame_rate_hz": rate,
            "stride": stride,
            "keyframes": conf.keyframes,
            "motion_px": conf.motion_px if conf.keyframes == "motion" else None,
            "frames": records,
        },
    )
    log.info(
        "frames: %d extracted, %d kept (every %d of %.3g fps)",
        len(records),
        int(keep.sum()),
        stride,
        rate,
    )
    return frames_dir
