"""Method presets and the runner that chains their stages into a run folder.

Stages never import each other; they hand over files with fixed names, and this module
calls them in order. `run.json` is written at the start (status "running") and again at
the end ("complete" or "failed" with the reason), with the full conf, its hash, the hash
of the observed input, per-stage timings, peak memory and versions. A stage whose conf
and inputs did not change since it last finished is skipped, so an interrupted run
resumes where it stopped.
"""

from __future__ import annotations

import copy
import hashlib
import logging
import platform
import resource
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

from . import (
    dense,
    fit,
    frames,
    fuse,
    mesh,
    peer_panorama,
    reproject,
    rig_sfm,
    scale,
    sfm,
    stitch,
    unwrap,
)
from .fileio import InputError, read_json, write_json
from .observed import load_camera, load_inspection, observed_dir, video_path
from .stage import conf_hash
from .stage import timed as stage_timed

log = logging.getLogger(__name__)

METHODS: dict[str, dict[str, Any]] = {
    "videoscope-unwrap": {
        "source": "001: SfM-based image unwrapping and stitching (Zhang et al.)",
        "min_registered_fraction": 0.5,
        "stages": {
            "frames": frames.confs["videoscope"],
            "sfm": sfm.confs["sequential-incremental"],
            "scale": scale.confs["known-size-local"],
            "fit": fit.confs["one-diameter"],
            "unwrap": unwrap.confs["paper"],
            "stitch": stitch.confs["weighted"],
            "mesh": mesh.confs["poisson-trimmed"],
        },
    },
}


def _panoramic(views: str, source: str) -> dict[str, Any]:
    return {
        "source": source,
        "chain": "panoramic",
        "min_registered_fraction": 0.5,
        "stages": {
            "frames": frames.confs["smooth-360"],
            "reproject": reproject.confs[views],
            "sfm": rig_sfm.confs["rig-sequential-incremental"],
            "scale": scale.confs["known-size"],
            "fit": fit.confs["one-diameter"],
            "dense": dense.confs["sgbm"],
            "fuse": fuse.confs["tsdf"],
        },
    }


METHODS["videoscope-unwrap"]["chain"] = "videoscope"
METHODS["panoramic"] = _panoramic(
    "paper", "000: 360° video → 9 views as a rigid rig → SfM → dense → mesh (Zhang et al.)"
)
METHODS["panoramic-side-view"] = _panoramic(
    "side-view", "000's CCTV-like baseline: one side-looking perspective view only"
)
METHODS["panoramic-front-view"] = _panoramic(
    "front-view", "000's CCTV-like baseline: one view along the pipe only"
)
METHODS["pycolmap-panorama"] = {
    "source": "the peer: pycolmap.panorama (COLMAP's panorama SfM example) on the same frames",
    "chain": "pycolmap-panorama",
    "min_registered_fraction": 0.5,
    "stages": {
        "frames": frames.confs["smooth-360"],
        "sfm": peer_panorama.confs["overlapping-sequential-incremental"],
        "scale": scale.confs["known-size"],
        "fit": fit.confs["one-diameter"],
    },
}


class RunFailed(RuntimeError):
    """The method could not finish; run.json says why and what was written."""


@dataclass
class RunResult:
    path: Path
    status: str
    reason: str | None
    timings: dict[str, float]


def observed_hash(observed: Path) -> str:
    """Identity of the observed input: the run belongs to these exact files."""
    h = hashlib.sha256()
    for name in ("camera.json", "inspection.json", "video.mp4"):
        path = Path(observed) / name
        if path.is_file():
            with open(path, "rb") as f:
                for block in iter(lambda f=f: f.read(1 << 20), b""):
                    h.update(block)
    return h.hexdigest()[:16]


def method_conf(method: str, overrides: dict[str, dict[str, Any]] | None = None) -> dict:
    if method not in METHODS:
        raise InputError(f"unknown method {method!r} (methods: {', '.join(sorted(METHODS))})")
    conf = copy.deepcopy(METHODS[method])
    for stage, values in (overrides or {}).items():
        if stage not in conf["stages"]:
            raise InputError(f"method {method}: no stage {stage!r} to override")
        unknown = set(values) - set(conf["stages"][stage])
        if unknown:
            raise InputError(f"method {method}: stage {stage} has no key(s) {sorted(unknown)}")
        conf["stages"][stage].update(values)
    return conf


def versions() -> dict[str, str]:
    import pycolmap

    def dist(name):
        try:
            return importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            return "unknown"

    return {
        "borebench": dist("borebench"),
        "pycolmap": pycolmap.__version__,
        "open3d": dist("open3d"),
        "opencv": dist("opencv-python-headless"),
        "python": platform.python_version(),
    }


@contextmanager
def stage_timer(
    out: Path, name: str, timings: dict[str, float], old: dict[str, float], resumed: list[str]
) -> Iterator[None]:
    """Time a stage; one skipped as already done keeps the time it took when it ran."""
    marker = out / f".{name}.done.json"
    before = marker.stat().st_mtime_ns if marker.is_file() else None
    with stage_timed(timings, name):
        yield
    if before is not None and marker.stat().st_mtime_ns == before and name in old:
        timings[name] = old[name]
        resumed.append(name)


def peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def check_registered(conf: dict[str, Any], out: Path) -> None:
    info = read_json(out / "sfm.json", "sfm.json")
    if info.get("registered_fraction", 0.0) < conf["min_registered_fraction"]:
        raise RunFailed(
            f"only {len(info.get('registered', []))} of {info['frames']} frames registered "
            f"(needs {conf['min_registered_fraction']:.0%})"
        )


def videoscope_chain(conf, observed: Path, video: Path, out: Path, timed, timings) -> None:
    st, inspection = conf["stages"], observed / "inspection.json"
    with timed(timings, "frames"):
        frames.main(st["frames"], video, out)
    with timed(timings, "sfm"):
        sfm.main(st["sfm"], out / "frames", observed / "camera.json", out, video)
    check_registered(conf, out)
    with timed(timings, "scale"):
        scale.main(st["scale"], out / "sfm" / "model", inspection, out)
    with timed(timings, "fit"):
        fit.main(st["fit"], out / "sparse", inspection, out)
    with timed(timings, "unwrap"):
        unwrap.main(st["unwrap"], out / "frames", out / "sparse", out / "fit.json", out)
    with timed(timings, "stitch"):
        stitch.main(st["stitch"], out / "unwrap", out)
    with timed(timings, "mesh"):
        mesh.main(st["mesh"], out / "sparse", out)


def _scale_and_fit(conf, observed: Path, out: Path, timed, timings) -> None:
    st, inspection = conf["stages"], observed / "inspection.json"
    check_registered(conf, out)
    with timed(timings, "scale"):
        scale.main(st["scale"], out / "sfm" / "model", inspection, out)
    with timed(timings, "fit"):
        fit.main(st["fit"], out / "sparse", inspection, out)


def panoramic_chain(conf, observed: Path, video: Path, out: Path, timed, timings) -> None:
    st, inspection, camera = conf["stages"], observed / "inspection.json", observed / "camera.json"
    with timed(timings, "frames"):
        frames.main(st["frames"], video, out)
    with timed(timings, "reproject"):
        reproject.main(st["reproject"], out / "frames", camera, inspection, out)
    with timed(timings, "sfm"):
        rig_sfm.main(st["sfm"], out / "views.json", camera, out)
    _scale_and_fit(conf, observed, out, timed, timings)
    with timed(timings, "dense"):
        dense.main(st["dense"], out / "views.json", out / "sparse", inspection, out)
    with timed(timings, "fuse"):
        fuse.main(st["fuse"], out / "dense", inspection, out)


def peer_chain(conf, observed: Path, video: Path, out: Path, timed, timings) -> None:
    st = conf["stages"]
    with timed(timings, "frames"):
        frames.main(st["frames"], video, out)
    with timed(timings, "sfm"):
        peer_panorama.main(st["sfm"], out / "frames", observed / "camera.json", out)
    _scale_and_fit(conf, observed, out, timed, timings)


CHAINS = {
    "videoscope": videoscope_chain,
    "panoramic": panoramic_chain,
    "pycolmap-panorama": peer_chain,
}


def dense_record(out: Path) -> dict[str, Any] | None:
    """Which dense path ran (DESIGN: recorded in run.json), where a method has one."""
    import pycolmap

    mesh_json = out / "mesh.json"
    if not (out / "dense").is_dir() or not mesh_json.is_file():
        return None
    return {
        "path": read_json(mesh_json, "mesh.json").get("path"),
        "pycolmap_has_cuda": pycolmap.has_cuda,
    }


def reconstruct(
    source: Path, method: str, out: Path, overrides: dict[str, dict[str, Any]] | None = None
) -> RunResult:
    """Run `method` on a dataset (or a folder of observed files) into the run folder `out`."""
    observed = observed_dir(source)
    video = video_path(observed)
    load_camera(observed / "camera.json")  # bad input fails here, in one line
    load_inspection(observed / "inspection.json")
    conf = method_conf(method, overrides)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {
        "method": method,
        "conf": conf,
        "conf_hash": conf_hash(conf),
        "input": {"observed": str(observed.resolve()), "observed_hash": observed_hash(observed)},
        "versions": versions(),
        "status": "running",
        "timings_s": {},
    }
    previous, old = out / "run.json", {}
    if previous.is_file():
        old = read_json(previous, "a run.json")
        if old.get("input", {}).get("observed_hash") != record["input"]["observed_hash"]:
            raise InputError(f"{out}: holds a run of another input; use another run folder")
    write_json(out / "run.json", record)
    timings = record["timings_s"]
    record["resumed_stages"] = []
    old_timings = old.get("timings_s", {})

    def timed(timings: dict[str, float], name: str):
        return stage_timer(out, name, timings, old_timings, record["resumed_stages"])

    try:
        CHAINS[conf["chain"]](conf, observed, video, out, timed, timings)
        record["dense"] = dense_record(out)
        record.update(status="complete", reason=None)
    except (RunFailed, InputError) as exc:
        record.update(status="failed", reason=str(exc))
        log.info("run failed: %s", exc)
    record["timings_s"]["total"] = sum(v for k, v in timings.items() if k != "total")
    record["peak_rss_bytes"] = peak_rss_bytes()
    write_json(out / "run.json", record)
    return RunResult(out, record["status"], record.get("reason"), record["timings_s"])
