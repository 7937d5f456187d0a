"""PNG images, 8- or 16-bit, grey, RGB or RGBA, in RGB channel order, written atomically."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .errors import InputError
from .files import write_bytes

_TO_BGR = {3: cv2.COLOR_RGB2BGR, 4: cv2.COLOR_RGBA2BGRA}
_TO_RGB = {3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGBA}
# PNG's "up" filter for every row instead of libpng's per-row choice: on rendered and
# decoded video frames (640 x 480) it encodes twice as fast, decodes 30 % faster and
# is 5 % smaller (copper-15mm's frames: 75 MB against 79 MB). Older OpenCV builds have
# no such option and keep the choice.
_HAS_FILTER = hasattr(cv2, "IMWRITE_PNG_FILTER")
_FILTER = (cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP) if _HAS_FILTER else ()


def encode_png(image: np.ndarray, compression: int = 1) -> bytes:
    """PNG bytes of an image (compression 0-9: 1 is fast, 6 is compact)."""
    arr = np.ascontiguousarray(image)
    if arr.ndim == 3 and arr.shape[2] in _TO_BGR:
        arr = cv2.cvtColor(arr, _TO_BGR[arr.shape[2]])
    ok, data = cv2.imencode(".png", arr, [cv2.IMWRITE_PNG_COMPRESSION, compression, *_FILTER])
    if not ok:
        raise OSError(f"could not encode a {arr.shape} {arr.dtype} image as PNG")
    return data.tobytes()


def write_png(path: Path, image: np.ndarray, compression: int = 1) -> None:
    write_bytes(path, encode_png(image, compression))


def read_png(path: Path) -> np.ndarray:
    """An image file as RGB(A) or grey, 8- or 16-bit; InputError when it is not one."""
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise InputError(f"{path}: not a readable image")
    if arr.ndim == 3 and arr.shape[2] in _TO_RGB:
        arr = cv2.cvtColor(arr, _TO_RGB[arr.shape[2]])
    return arr


_TO_RGBA = {1: cv2.COLOR_GRAY2RGBA, 3: cv2.COLOR_BGR2RGBA, 4: cv2.COLOR_BGRA2RGBA}


def read_rgba(path: Path) -> np.ndarray:
    """An 8-bit image file as RGBA (opaque where it has no alpha) in one conversion;
    InputError when it is not one."""
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.dtype != np.uint8:
        raise InputError(f"{path}: not a readable 8-bit image")
    return cv2.cvtColor(arr, _TO_RGBA[1 if arr.ndim == 2 else arr.shape[2]])


def common_size(folder: Path, names: list[str], source: str) -> tuple[int, int]:
    """The one size (width, height) of the images `names` in `folder`; a missing image or
    images of different sizes are refused, naming them."""
    sizes: dict[tuple[int, int], list[str]] = {}
    for name in names:
        image = cv2.imread(str(Path(folder) / name), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise InputError(f"{source}: image {name} is missing or unreadable in {folder}")
        sizes.setdefault((image.shape[1], image.shape[0]), []).append(name)
    if len(sizes) > 1:
        parts = "; ".join(f"{w}x{h}: {', '.join(n)}" for (w, h), n in sorted(sizes.items()))
        raise InputError(
            f"{folder}: images of different sizes ({parts}); one camera needs one size"
        )
    if not sizes:
        raise InputError(f"{source}: no images")
    return next(iter(sizes))
