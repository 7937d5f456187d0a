"""The methods: each an ordered list of stage presets, with checks after some of them.

A step names a stage module of this package and one of its presets (`confs`); its name
in the method (timings, `--set`) is the stage's NAME. Adding a method is one entry here
(plus its new stage modules).
"""

from __future__ import annotations

from dataclasses import dataclass

from formats.files import read_json_object
from formats.layout import RUN

from .stage import RunFailed


@dataclass(frozen=True)
class MinRegistered:
    """After SfM: at least this fraction of the frames must be registered."""

    fraction: float

    def __call__(self, out) -> None:
        info = read_json_object(out / RUN.sfm_record, "the SfM stage's sfm.json")
        if info.get("registered_fraction", 0.0) < self.fraction:
            pieces = info.get("pieces", [])
            split = "; ".join(
                f"frames {p['first']}–{p['last']}: {p['frames']} "
                f"({p['video_share']:.0%} of the video)"
                for p in pieces
            )
            raise RunFailed(
                f"only {len(info.get('registered', []))} of {info['frames']} frames registered "
                f"(needs {self.fraction:.0%})"
                + (f"; mapping split into {len(pieces)} models: {split}" if len(pieces) > 1 else "")
            )

    def to_json(self) -> dict:
        return {"check": "min_registered_fraction", "fraction": self.fraction}


@dataclass(frozen=True)
class Step:
    stage: str  # a module of pipeline/, or the dotted path of a stage module elsewhere
    preset: str  # a key of that module's `confs`
    checks: tuple[MinRegistered, ...] = ()


@dataclass(frozen=True)
class Method:
    source: str
    steps: tuple[Step, ...]


REGISTERED = (MinRegistered(0.5),)
# Every method starts with the camera: calibrated from the checkerboard clip where the
# dataset has one, else the nominal one; `--set calibrate.source=nominal|checkerboard`
# forces either (pipeline/calibrate.py).
CALIBRATE = Step("calibrate", "auto")
SCALE_AND_FIT = (Step("scale", "known-size"), Step("fit", "one-diameter"))


def panoramic(views: str, source: str, dense: str = "sgbm", fuse: str = "tsdf") -> Method:
    """000's chain with a choice of perspective views (and of views for dense stereo)."""
    return Method(
        source,
        (
            CALIBRATE,
            Step("frames", "smooth-360"),
            Step("reproject", views),
            Step("rig_sfm", "rig-sequential-incremental", REGISTERED),
            *SCALE_AND_FIT,
            Step("dense", dense),
            Step("fuse", fuse),
        ),
    )


def classic(preset: str, source: str) -> Method:
    """001's chain with 003's classic OpenCV SfM (`classic_sfm`) in place of pycolmap's."""
    return Method(
        source,
        (
            CALIBRATE,
            Step("frames", "videoscope"),
            # 003 stabilised with VidStab: off by default, `--set stabilise.enabled=true`.
            Step("stabilise", "off"),
            Step("classic_sfm", preset, REGISTERED),
            Step("scale", "known-size-local"),
            Step("fit", "one-diameter"),
            Step("unwrap", "paper"),
            Step("stitch", "weighted"),
            Step("mesh", "poisson-trimmed"),
        ),
    )


METHODS: dict[str, Method] = {
    "videoscope-unwrap": Method(
        "001: SfM-based image unwrapping and stitching (Zhang et al.)",
        (
            CALIBRATE,
            Step("frames", "videoscope"),
            Step("sfm", "sequential-incremental", REGISTERED),
            Step("scale", "known-size-local"),
            Step("fit", "one-diameter"),
            Step("unwrap", "paper"),
            Step("stitch", "weighted"),
            Step("mesh", "poisson-trimmed"),
        ),
    ),
    "classic": classic(
        "bundle-adjusted",
        "003: classic OpenCV SfM (SIFT, FLANN ratio 0.65, RANSAC F, E + recoverPose, PnP, "
        "triangulatePoints, SciPy BA)",
    ),
    "classic-no-ba": classic(
        "no-ba",
        "003 as it was: the same classic OpenCV SfM without the bundle adjustment",
    ),
    "panoramic": panoramic(
        "by-camera",
        "000: 360° video → 12 pitched views (000's 9 for a stitched two-lens camera) as a "
        "rigid rig → SfM → dense (a ring of views square to the path) → mesh of the depths "
        "another pair confirms (Zhang et al.)",
        dense="sgbm-ring",
        fuse="tsdf-confirmed",
    ),
    "panoramic-side-view": panoramic(
        "side-view", "000's CCTV-like baseline: one side-looking perspective view only"
    ),
    "panoramic-front-view": panoramic(
        "front-view", "000's CCTV-like baseline: one view along the pipe only"
    ),
    "laser-profile": Method(
        "002: laser ring profiler stepped by a robot (Summan et al.): calibration, radial "
        "line scan, triangulation, fitted rings placed by the robot's steps, stacked",
        (
            CALIBRATE,
            Step("laser_calibrate", "reference-pipe"),
            Step("laser_rings", "radial-scan"),
            Step("laser_profiles", "plane-fit"),
            Step("laser_poses", "robot-steps"),
            Step("laser_surface", "stacked-rings"),
        ),
    ),
    "laser-profile-sfm": Method(
        "beyond 002: the laser rings placed by fisheye SfM, its metric scale from the rings' "
        "triangulated diameter instead of a known one",
        (
            CALIBRATE,
            Step("laser_calibrate", "reference-pipe"),
            Step("laser_rings", "radial-scan"),
            Step("laser_profiles", "plane-fit"),
            Step("frames", "videoscope"),
            Step("sfm", "sequential-incremental", REGISTERED),
            Step("scale", "laser-size"),
            Step("laser_surface", "stacked-rings"),
        ),
    ),
    "pycolmap-panorama": Method(
        "the peer: pycolmap.panorama (COLMAP's panorama SfM example) on the same frames",
        (
            CALIBRATE,
            Step("frames", "smooth-360"),
            Step("peer_panorama", "overlapping-sequential-incremental", REGISTERED),
            *SCALE_AND_FIT,
        ),
    ),
}
