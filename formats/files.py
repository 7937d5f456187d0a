"""Atomic writes and checked JSON reads.

One rule for every file BoreBench writes: the content goes into a temporary sibling, is
flushed to disk (fsync), and is renamed onto the target, so a reader sees the old file or
the whole new one and an interrupted write leaves nothing that looks complete. The new
file keeps the mode of the one it replaces, else the usual one (0666 less the umask).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError


def _mode_for(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


@contextmanager
def atomic_path(path: Path, keep_name: bool = False) -> Iterator[Path]:
    """A temporary path beside `path` to write into; fsynced and renamed onto `path` when
    the block succeeds, removed when it fails.

    The temporary file is hidden and ends in ".tmp", so no folder listing mistakes it for
    an output. With `keep_name` it has the target's own name, in a hidden temporary
    folder, for writers that choose the format by the file name (Open3D)."""
    path = Path(path)
    folder = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if keep_name:
            folder = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
            tmp = folder / path.name
        else:
            fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            os.close(fd)
            tmp = Path(name)
    except OSError as exc:  # a user's output path that cannot be written
        raise InputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, _mode_for(path))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
        if folder is not None:
            folder.rmdir()


def write_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: Path, data: Any, allow_nan: bool = True) -> None:
    """JSON, indented (`allow_nan` False: refuse NaN and infinity, which JSON lacks)."""
    write_text(path, json.dumps(data, indent=2, allow_nan=allow_nan) + "\n")


def write_npy(path: Path, array: np.ndarray) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.save(f, array)


def read_json(path: Path, what: str) -> Any:
    """A JSON file's content, or InputError naming the file and what it should be."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: missing (expected {what})")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc}); expected {what}") from None


def read_json_object(path: Path, what: str) -> dict[str, Any]:
    """`read_json` for files that must hold one JSON object."""
    data = read_json(path, what)
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object ({what}), got {type(data).__name__}")
    return data
