"""Frame names: a frame is named by its index in the video, everywhere.

Truth models, extracted frames, strips and exports all call video frame k `000k.png`
(six digits), so any output matches the truth by name.
"""

from __future__ import annotations

import re
from pathlib import Path

FRAME_SUFFIX = ".png"
FRAME_GLOB = "[0-9][0-9][0-9][0-9][0-9][0-9]*.png"  # frame images in a folder


def frame_name(index: int, suffix: str = FRAME_SUFFIX) -> str:
    """The name of video frame `index` (`000123.png`; other suffixes for other files)."""
    return f"{int(index):06d}{suffix}"


def frame_index(name: str) -> int:
    """The video index of a frame name (`000123.png` → 123); ValueError otherwise."""
    stem = Path(name).stem
    if not stem.isdigit():
        raise ValueError(f"{name!r} is not a frame name like 000123.png")
    return int(stem)


def frame_names(folder: Path) -> list[str]:
    """The frame images in a folder, in video order."""
    return sorted(p.name for p in Path(folder).glob(FRAME_GLOB) if p.stem.isdigit())


def number_in_name(name: str) -> int | None:
    """The frame a foreign image name gives: the last number in its stem
    (`img_0042.jpg` → 42), None if it has none."""
    numbers = re.findall(r"\d+", Path(name).stem)
    return int(numbers[-1]) if numbers else None


def folder_name(text: str, limit: int = 64) -> str:
    """A single, harmless path component from a free-form name (a scene's `name`): only
    letters, digits, '.', '_' and '-', no leading dot, at most `limit` characters; so
    "/somewhere/else" or "../../x" cannot lead a sweep's folders outside it."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", text).lstrip("._")[:limit]
    return safe or "scene"
