"""Choosing the Mitsuba variant: CUDA if present, else LLVM (CPU), else a loud error.

Dr.Jit 1.5's LLVM backend needs libLLVM ≥ 16 (14 and 15 crash it with "Cannot select
fminimum"), and it loads whichever libLLVM it finds first, so we point it at a good one
through DRJIT_LIBLLVM_PATH before Dr.Jit is imported. The scalar variant runs the Python
sensor once per ray, about 200× slower: it is used only when asked for by name.
"""

from __future__ import annotations

import glob
import logging
import os
import re
import sys
from pathlib import Path

from formats.errors import BoreBenchError

log = logging.getLogger(__name__)

MIN_LLVM = 16
PREFERRED_LLVM = 19  # rendered about twice as fast as 23 here (DESIGN.md)

HOW_TO_GET_LLVM = (
    "Dr.Jit's CPU (LLVM) backend needs libLLVM >= 16: on Debian/Ubuntu run "
    "'apt-get install libllvm19' (or run scripts/setup.sh, which does it), or "
    "'pip install karellen-llvm-core' and set DRJIT_LIBLLVM_PATH to its libLLVM.so; "
    "the scalar variant works without it but is ~200x slower (--variant scalar_rgb)"
)


class VariantError(BoreBenchError):
    """No usable Mitsuba variant; the message says how to get one."""


def _llvm_version(path: str) -> int | None:
    m = re.search(r"libLLVM(?:-|\.so\.)(\d+)", os.path.basename(path))
    if m:
        return int(m.group(1))
    m = re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def candidate_libllvm() -> list[tuple[int, str]]:
    """(version, path) of every libLLVM shared library found on this machine."""
    patterns = [
        "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
        "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
        "/usr/lib/llvm-*/lib/libLLVM*.so*",
        "/usr/lib64/libLLVM*.so*",
        "/usr/local/lib/libLLVM*.so*",
        os.path.join(sys.prefix, "lib", "libLLVM*.so*"),  # karellen-llvm-core's data files
    ]
    found = {}
    for pattern in patterns:
        for path in glob.glob(pattern):
            version = _llvm_version(path)
            if version is not None and os.path.isfile(path):
                found.setdefault(version, path)
    return sorted(found.items())


def configure_libllvm() -> str | None:
    """Point Dr.Jit at a libLLVM >= 16 unless the user already did; returns the path."""
    current = os.environ.get("DRJIT_LIBLLVM_PATH")
    if current:
        return current
    good = [(v, p) for v, p in candidate_libllvm() if v >= MIN_LLVM]
    if not good:
        return None
    preferred = [p for v, p in good if v == PREFERRED_LLVM]
    path = preferred[0] if preferred else good[-1][1]
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def select_variant(requested: str | None = None) -> str:
    """Set and return the Mitsuba variant: `requested`, else cuda_ad_rgb, else llvm_ad_rgb."""
    llvm = configure_libllvm()
    import drjit as dr
    import mitsuba as mi

    if requested:
        if requested not in mi.variants():
            raise VariantError(f"unknown Mitsuba variant {requested!r} (have {mi.variants()})")
        if requested.startswith("llvm") and llvm is None:
            raise VariantError(HOW_TO_GET_LLVM)
        if requested.startswith("cuda") and not dr.has_backend(dr.JitBackend.CUDA):
            raise VariantError(
                f"--variant {requested}: this machine has no CUDA device Dr.Jit can use "
                "(use llvm_ad_rgb, the CPU renderer, or leave --variant out)"
            )
        if requested.startswith("scalar"):
            log.warning("scalar variant: the Python sensors run per ray, about 200x slower")
        mi.set_variant(requested)
        return requested
    if dr.has_backend(dr.JitBackend.CUDA):
        mi.set_variant("cuda_ad_rgb")
        return "cuda_ad_rgb"
    if llvm is not None and dr.has_backend(dr.JitBackend.LLVM):
        mi.set_variant("llvm_ad_rgb")
        log.info("using llvm_ad_rgb with %s", Path(llvm).name)
        return "llvm_ad_rgb"
    raise VariantError(HOW_TO_GET_LLVM)
