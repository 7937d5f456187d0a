"""Versions of BoreBench and the libraries it ran with, and the identity of its code.

`versions()` goes into metadata.json, run.json and the results history. The code's
identity decides when a finished stage is stale: a hash of the source files of the
packages a stage runs (its own package and this one), so any edit to them reruns it,
in a checkout or an installed copy alike; the git commit and whether the checkout had
uncommitted changes are recorded beside it for people.
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
from functools import cache
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Key in the record → distribution name.
LIBRARIES = {
    "mitsuba": "mitsuba",
    "drjit": "drjit",
    "numpy": "numpy",
    "pycolmap": "pycolmap",
    "open3d": "open3d",
    "opencv": "opencv-python-headless",
}


def dist_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "unknown"


def versions(*libraries: str) -> dict[str, str]:
    """borebench, its commit where known, the given libraries (keys of LIBRARIES) and
    Python."""
    out = {"borebench": dist_version("borebench")}
    commit = git_state()
    if commit is not None:
        out["git_commit"] = commit[0] + ("-dirty" if commit[1] else "")
    for key in libraries:
        out[key] = dist_version(LIBRARIES[key])
    out["python"] = platform.python_version()
    return out


@cache
def git_state() -> tuple[str, bool] | None:
    """(commit, has uncommitted changes) of the BoreBench checkout; None when installed."""
    if not (ROOT / ".git").exists():
        return None
    try:
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
        )
    except OSError:
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip(), bool(dirty.stdout.strip())


def git_commit() -> str | None:
    state = git_state()
    return None if state is None else state[0]


@cache
def source_hash(*packages: str) -> str:
    """Hash of every Python source file of the given top-level packages (and this one)."""
    h = hashlib.sha256()
    for package in sorted({*packages, "formats"}):
        for path in sorted((ROOT / package).rglob("*.py")):
            h.update(path.relative_to(ROOT).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]
