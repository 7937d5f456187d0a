"""What every stage shares: a key from its conf and inputs, and skipping finished work.

A stage writes `.<name>.done.json` into its output folder last, holding the key of the
conf and inputs it ran with; a later run with the same key skips the stage (resume after
an interruption), any other key reruns it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

from .fileio import write_json

log = logging.getLogger(__name__)


def fingerprint(path: Path) -> str:
    """Cheap identity of a file or folder: names, sizes and modification times."""
    path = Path(path)
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        st = f.stat()
        h.update(f"{f.relative_to(path.parent)}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:16]


def code_version() -> str:
    try:
        return importlib_metadata.version("borebench")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def stage_key(name: str, conf: dict[str, Any], inputs: dict[str, Path]) -> str:
    """Key of a stage run: its conf, its inputs as they are now and the code version."""
    blob = json.dumps(
        {
            "stage": name,
            "conf": conf,
            "inputs": {k: fingerprint(v) for k, v in inputs.items()},
            "version": code_version(),
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def conf_hash(conf: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(conf, sort_keys=True).encode()).hexdigest()[:16]


def is_done(out_dir: Path, name: str, key: str) -> bool:
    marker = Path(out_dir) / f".{name}.done.json"
    if not marker.is_file():
        return False
    try:
        return json.loads(marker.read_text()).get("key") == key
    except json.JSONDecodeError:
        return False


def mark_done(out_dir: Path, name: str, key: str, info: dict[str, Any] | None = None) -> None:
    write_json(Path(out_dir) / f".{name}.done.json", {"key": key, **(info or {})})


@contextmanager
def timed(timings: dict[str, float], name: str) -> Iterator[None]:
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = time.perf_counter() - t0
