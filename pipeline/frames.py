"""Stage: frames at an interval from the inspection video, optionally without blurred ones.

000 extracts 1-3 frames per second from smooth video and 5-10 from shaky video; a
videoscope pushed by hand needs denser frames still. Frames keep their video index as
name (`%06d.png`), so they match any truth by name. A mask of pixels that are never lit
(outside a fisheye's image circle) is written beside them.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .fileio import InputError, write_image, write_json
from .stage import is_done, mark_done, stage_key

log = logging.getLogger(__name__)

NAME = "frames"
confs: dict[str, dict[str, Any]] = {
    # `stride`: every n-th video frame; `per_second`: that many per second instead.
    "videoscope": {"stride": None, "per_second": 15.0, "drop_blurred": False, "blur_ratio": 0.5},
    "videoscope-shaky": {
        "stride": None,
        "per_second": 30.0,
        "drop_blurred": True,
        "blur_ratio": 0.5,
    },
    "smooth-360": {"stride": None, "per_second": 1.0, "drop_blurred": False, "blur_ratio": 0.5},
    "shaky-360": {"stride": None, "per_second": 8.0, "drop_blurred": True, "blur_ratio": 0.5},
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


def _stride(conf: dict[str, Any], rate: float) -> int:
    if conf.get("per_second"):
        return max(1, int(round(rate / conf["per_second"])))
    return max(1, int(conf["stride"]))


def main(conf: dict[str, Any], video: Path, out_dir: Path) -> Path:
    import av

    out_dir = Path(out_dir)
    frames_dir = out_dir / "frames"
    key = stage_key(NAME, conf, {"video": video})
    if is_done(out_dir, NAME, key):
        log.info("frames: done already")
        return frames_dir
    frames_dir.mkdir(parents=True, exist_ok=True)
    for old in frames_dir.glob("*.png"):  # from an earlier run with another conf
        old.unlink()
    try:
        container = av.open(str(video))
    except (av.error.FFmpegError, OSError) as exc:
        raise InputError(f"{video}: not a readable video ({exc})") from None
    records, lit = [], None
    with container:
        stream = container.streams.video[0]
        rate = float(stream.average_rate or stream.base_rate or 30)
        stride = _stride(conf, rate)
        try:
            for index, frame in enumerate(container.decode(video=0)):
                if index % stride:
                    continue
                image = frame.to_ndarray(format="rgb24")
                lit = image.max(axis=2) > 8 if lit is None else lit | (image.max(axis=2) > 8)
                name = f"{index:06d}.png"
                write_image(frames_dir / name, image)
                t = float(frame.time) if frame.time is not None else index / rate
                records.append(
                    {"name": name, "index": index, "time_s": t, "sharpness": sharpness(image)}
                )
        except av.error.FFmpegError as exc:
            raise InputError(
                f"{video}: corrupt video after {len(records)} frames ({exc})"
            ) from None
    if not records:
        raise InputError(f"{video}: no frames could be decoded")
    values = np.array([r["sharpness"] for r in records])
    keep = (
        keep_sharp(values, conf["blur_ratio"])
        if conf["drop_blurred"]
        else np.ones(len(values), bool)
    )
    for r, k in zip(records, keep, strict=True):
        r["kept"] = bool(k)
        if not k:
            (frames_dir / r["name"]).unlink()
    # Pixels never lit in any frame lie outside the image (e.g. a fisheye's image circle).
    write_image(frames_dir.parent / "frames_mask.png", (lit * 255).astype(np.uint8))
    write_json(
        frames_dir.parent / "frames.json",
        {"video": str(video), "frame_rate_hz": rate, "stride": stride, "frames": records},
    )
    log.info(
        "frames: %d extracted, %d kept (every %d of %.3g fps)",
        len(records),
        int(keep.sum()),
        stride,
        rate,
    )
    mark_done(out_dir, NAME, key, {"frames": int(keep.sum())})
    return frames_dir
