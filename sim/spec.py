"""Scene specs: the validated description of a pipe, its probe, its motion and its rendering.

A spec is a TOML file (``scenes/*.toml``). Every quantity carries a unit and is stored
in SI after validation. Unknown keys, wrong types, missing units and impossible values
are errors that name the file and the field path (see :func:`load_spec`).

The spec model knows nothing about Mitsuba; ``sim.mitsuba_scene`` turns it into one.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from formats.errors import BoreBenchError

from .laser import laser_wall_check
from .materials import MATERIALS
from .units import (
    Angle,
    Frequency,
    Intensity,
    Length,
    Power,
    Radiance,
    Resolution,
    Speed,
    Time,
)

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"


class SpecError(BoreBenchError):
    """A scene spec that cannot be used; the message is one line naming file and field."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# --------------------------------------------------------------------------- pipe


class Straight(_Model):
    """A straight run of pipe."""

    type: Literal["straight"]
    length: Length = Field(description="Length along the centreline.", gt=0)


class Bend(_Model):
    """A circular bend (an arc of the centreline)."""

    type: Literal["bend"]
    radius: Length = Field(description="Bend radius of the centreline.", gt=0)
    angle: Angle = Field(description="Bend angle, up to 180 deg.", gt=0, le=math.pi + 1e-9)
    toward: Literal["up", "down", "left", "right"] = Field(
        description="Direction the pipe turns toward, seen looking along +s with θ = 0 on top."
    )


class Reducer(_Model):
    """A concentric reducer (or expander): the section size changes linearly along it."""

    type: Literal["reducer"]
    length: Length = Field(description="Length along the centreline.", gt=0)
    diameter: Length | None = Field(None, description="Diameter at its end (round).", gt=0)
    width: Length | None = Field(None, description="Width at its end (box).", gt=0)
    height: Length | None = Field(None, description="Height at its end (box).", gt=0)


Segment = Annotated[Straight | Bend | Reducer, Field(discriminator="type")]


class Pipe(_Model):
    """The pipe: its cross-section, its centreline and its ends."""

    section: Literal["round", "box"] = Field(description="Cross-section shape.")
    diameter: Length | None = Field(None, description="Inner diameter (round sections).", gt=0)
    width: Length | None = Field(None, description="Inner width (box sections).", gt=0)
    height: Length | None = Field(None, description="Inner height (box sections).", gt=0)
    wall_thickness: Length = Field(
        0.002, description="Wall thickness: the depth of holes and slots.", gt=0
    )
    heading: Angle = Field(0.0, description="Azimuth of the first segment, from +X toward +Y.")
    inclination: Angle = Field(
        0.0,
        description="Elevation of the first segment; '-90 deg' is a shaft going down.",
        ge=-math.pi / 2 - 1e-9,
        le=math.pi / 2 + 1e-9,
    )
    segments: list[Segment] = Field(description="Centreline pieces, in order.", min_length=1)
    start: Literal["open", "closed"] = Field("open", description="The start of the pipe.")
    end: Literal["open", "closed"] = Field(
        "open", description="The end of the pipe; 'closed' puts a floor/cap there."
    )
    ovality: float = Field(
        0.0,
        description="Round sections: (Dmax - Dmin) / diameter; the section is an ellipse "
        "with (Dmax + Dmin) / 2 = diameter, the same all along the pipe.",
        ge=0,
        lt=0.5,
    )
    ovality_angle: Angle = Field(
        0.0, description="θ of the major axis (Dmax) of an oval section, from the top."
    )

    @model_validator(mode="after")
    def _sizes(self) -> Pipe:
        if self.section == "round":
            if self.diameter is None:
                raise ValueError("a round section needs 'diameter'")
            if self.width is not None or self.height is not None:
                raise ValueError("a round section takes 'diameter', not 'width'/'height'")
        elif self.ovality:
            raise ValueError("ovality: only round sections can be oval")
        else:
            if self.width is None or self.height is None:
                raise ValueError("a box section needs 'width' and 'height'")
            if self.diameter is not None:
                raise ValueError("a box section takes 'width' and 'height', not 'diameter'")
        size = self.max_size()
        aspect = None if self.section == "round" else self.width / self.height
        for i, seg in enumerate(self.segments):
            if isinstance(seg, Bend) and seg.radius <= size / 2:
                raise ValueError(
                    f"segments[{i}]: bend radius {seg.radius * 1e3:g} mm must exceed half the "
                    f"section size ({size * 500:g} mm)"
                )
            if isinstance(seg, Reducer):
                if self.section == "round" and (seg.diameter is None or seg.width or seg.height):
                    raise ValueError(f"segments[{i}]: a round reducer needs only 'diameter'")
                if self.section == "box":
                    if seg.width is None or seg.height is None or seg.diameter is not None:
                        raise ValueError(f"segments[{i}]: a box reducer needs 'width' and 'height'")
                    if abs(seg.width / seg.height - aspect) > 1e-6 * aspect:
                        raise ValueError(
                            f"segments[{i}]: a box reducer must keep the width/height ratio"
                        )
        return self

    def max_size(self) -> float:
        """Largest section dimension anywhere along the pipe (m)."""
        sizes = [self.diameter or max(self.width, self.height)]
        for seg in self.segments:
            if isinstance(seg, Reducer):
                sizes.append(seg.diameter or max(seg.width, seg.height))
        return max(sizes)

    def min_half_size(self) -> float:
        """Smallest distance from the centreline to the wall anywhere (m)."""
        halves = [(self.diameter or min(self.width, self.height)) / 2]
        for seg in self.segments:
            if isinstance(seg, Reducer):
                halves.append((seg.diameter or min(seg.width, seg.height)) / 2)
        return min(halves) * (1 - self.ovality / 2)  # an oval's minor semi-axis

    def length(self) -> float:
        """Total centreline length (m)."""
        return sum(s.radius * s.angle if isinstance(s, Bend) else s.length for s in self.segments)


# --------------------------------------------------------------------------- wall


Richness = Literal["poor", "medium", "rich"]
RICHNESS_LEVELS: dict[str, float] = {"poor": 0.15, "medium": 0.5, "rich": 0.9}
# The material registry's names: a new recipe is accepted (and documented) with no edit here.
MaterialName = Literal[tuple(MATERIALS)]


class Wall(_Model):
    """The inner wall surface: material, texture richness and atlas resolution."""

    material: MaterialName = Field(
        description="Wall material; decides colour, relief, roughness and metalness: "
        + ", ".join(f"`{name}` ({m.summary})" for name, m in MATERIALS.items())
        + "."
    )
    richness: Richness | Annotated[float, Field(ge=0, le=1)] = Field(
        "medium",
        description="Texture richness: 'poor', 'medium', 'rich' or a number in [0, 1]. "
        "Poor walls starve feature matching, as in the seeds.",
    )
    colour: tuple[float, float, float] | None = Field(
        None, description="Base colour override, linear RGB in [0, 1] (e.g. blue PVC)."
    )
    joint_spacing: Length | None = Field(
        None, description="Spacing of pipe joints or rings painted on the wall.", gt=0
    )
    atlas_resolution: Resolution = Field(
        description="Texel density of the wall atlas (e.g. '20 px/mm').", gt=0
    )

    def richness_value(self) -> float:
        """Richness as a number in [0, 1]."""
        if isinstance(self.richness, str):
            return RICHNESS_LEVELS[self.richness]
        return float(self.richness)


# --------------------------------------------------------------------------- contents


class Deposit(_Model):
    """Material lying on or stuck to the wall (sediment, grease, scale): geometry and paint."""

    type: Literal["sediment", "grease", "scale"]
    s_start: Length = Field(description="Where it begins along s.", ge=0)
    s_end: Length = Field(description="Where it ends along s.", gt=0)
    theta: Angle = Field(math.pi, description="Angle of its middle (180 deg = bottom).")
    extent: Angle = Field(
        math.radians(90), description="Angular width around the wall.", gt=0, le=2 * math.pi
    )
    thickness: Length = Field(description="Largest thickness (how far it sticks out).", ge=0)

    @model_validator(mode="after")
    def _range(self) -> Deposit:
        if self.s_end <= self.s_start:
            raise ValueError("s_end must be greater than s_start")
        return self


class Water(_Model):
    """Standing water at the bottom of a horizontal run."""

    depth: Length = Field(description="Water depth at the lowest point.", gt=0)
    s_start: Length = Field(0.0, description="Where the water begins along s.", ge=0)
    s_end: Length | None = Field(None, description="Where it ends (default: the pipe end).", gt=0)
    turbidity: float = Field(0.6, description="0 = clear, 1 = opaque brown.", ge=0, le=1)
    floating: float = Field(
        0.5,
        description=(
            "What floats on it, 0 (a clean surface) to 1 (scummy): a film, foam, bits of "
            "debris; leaves that fall on the water float on it."
        ),
        ge=0,
        le=1,
    )


class Leaves(_Model):
    """Fallen leaves lying on the bottom: painted into the atlas with a slight bulge (those
    that fall on standing water float on it, painted onto the water)."""

    count: int = Field(description="Number of leaves.", ge=1)
    size: Length = Field(description="Typical leaf length.", gt=0)
    s_start: Length = Field(0.0, description="Where leaves begin along s.", ge=0)
    s_end: Length | None = Field(None, description="Where they end (default: the pipe end).", gt=0)
    spread: Angle = Field(
        math.radians(60), description="Angular band around the bottom they lie in.", gt=0
    )


class _DefectBase(_Model):
    s: Length = Field(description="Position along the centreline.", ge=0)
    theta: Angle = Field(
        description="Angle around the centreline from the top, clockwise looking along +s "
        "(box sections: the direction from the centre).",
    )


class Hole(_DefectBase):
    """A round hole through the wall."""

    type: Literal["hole"]
    diameter: Length = Field(gt=0, description="Hole diameter.")


class Slot(_DefectBase):
    """A machined slot through the wall (a stadium shape)."""

    type: Literal["slot"]
    length: Length = Field(gt=0, description="Slot length, end to end.")
    width: Length = Field(gt=0, description="Slot width.")
    orientation: Angle = Field(0.0, description="0 deg = along s, 90 deg = around the pipe.")


class Crack(_DefectBase):
    """A crack: a thin dark groove with a ragged path."""

    type: Literal["crack"]
    length: Length = Field(gt=0, description="Crack length.")
    width: Length = Field(gt=0, description="Crack opening.")
    depth: Length = Field(0.0005, gt=0, description="Groove depth.")
    orientation: Angle = Field(0.0, description="0 deg = along s, 90 deg = around the pipe.")


class Pit(_DefectBase):
    """A corrosion pit: a small round depression in the wall."""

    type: Literal["pit"]
    diameter: Length = Field(gt=0, description="Pit diameter.")
    depth: Length = Field(gt=0, description="Pit depth.")


class Corrosion(_DefectBase):
    """A corrosion patch: rust colour, roughness and a shallow loss of material."""

    type: Literal["corrosion"]
    size: Length = Field(gt=0, description="Patch diameter.")
    depth: Length = Field(0.0002, ge=0, description="Mean material loss.")


class Dent(_DefectBase):
    """A dent: the wall pushed smoothly inward."""

    type: Literal["dent"]
    diameter: Length = Field(gt=0, description="Dent diameter.")
    depth: Length = Field(gt=0, description="How far the wall is pushed in.")


Defect = Annotated[Hole | Slot | Crack | Pit | Corrosion | Dent, Field(discriminator="type")]


# --------------------------------------------------------------------------- probe


class NominalError(_Model):
    """How a datasheet or an old calibration misses the true camera (σ of normal draws,
    seeded by the spec's seed)."""

    focal: float = Field(0.0, description="Relative error of fx and fy.", ge=0, le=0.1)
    principal_point: float = Field(
        0.0, description="Error of cx, cy as a fraction of the width and height.", ge=0, le=0.1
    )
    distortion: float = Field(
        0.0, description="Absolute error of each fisheye coefficient k1..k4.", ge=0, le=0.1
    )


class CalibrationClip(_Model):
    """A checkerboard filmed through the probe's camera before the inspection (003): the
    board at a spread of distances, tilts and places in the image, lit by the probe's LEDs
    and the workshop's light."""

    inner_corners: tuple[int, int] = Field(
        (9, 6), description="Corners where four squares meet: columns, rows."
    )
    square: Length = Field(description="Side of one printed square.", gt=0)
    frames: int = Field(40, description="Views of the board.", ge=4, le=200)
    max_tilt: Angle = Field(
        math.radians(45), description="Largest tilt of the board from facing the camera.", ge=0
    )
    fill: float = Field(
        0.6,
        description="The board's size as a fraction of the field of view at the nearest view.",
        gt=0,
        le=1,
    )
    ambient: Radiance = Field(
        0.05, description="Radiance of the workshop's light around the board.", ge=0
    )
    spp: int = Field(32, description="Samples per pixel (edges are what calibration reads).", ge=1)

    @model_validator(mode="after")
    def _board(self) -> CalibrationClip:
        if min(self.inner_corners) < 3 or self.inner_corners[0] == self.inner_corners[1]:
            raise ValueError(
                "inner_corners must be two different counts ≥ 3 (a square board's "
                "orientation is ambiguous)"
            )
        if self.max_tilt >= math.radians(75):
            raise ValueError("max_tilt must be below 75 deg (corners vanish at grazing views)")
        return self


class Stitch(_Model):
    """Two back-to-back fisheyes stitched into the equirectangular frame, as a consumer 360°
    camera makes it (000's GoPro Fusion). The lenses sit on the optical axis (z), one each
    side of the camera centre, and each covers its half of the sphere; the stitcher maps
    every direction as if its point lay at `distance` from the centre, so nearer and
    farther points are misplaced near the seam (the ring at 90° from the axis), and in the
    `blend` band either side of it the two lenses' images are cross-faded. The camera
    centre of the truth poses is the midpoint between the lenses."""

    baseline: Length = Field(
        description="Distance between the two lenses' centres (the Fusion's body is about "
        "40 mm thick).",
        gt=0,
        le=0.2,
    )
    distance: Length = Field(
        description="Distance the stitcher assumes to every point (its stitch distance).", gt=0
    )
    blend: Angle = Field(
        math.radians(5),
        description="Width of the cross-faded band around the seam (0: a hard seam).",
        ge=0,
        le=math.radians(40) + 1e-9,
    )


class Camera(_Model):
    """The camera: a COLMAP camera model and its image formation."""

    model: Literal["PINHOLE", "OPENCV_FISHEYE", "EQUIRECTANGULAR"] = Field(
        description="COLMAP camera model."
    )
    width: int = Field(description="Image width in pixels.", ge=16, le=8192)
    height: int = Field(description="Image height in pixels.", ge=8, le=8192)
    fov: Angle | None = Field(
        None,
        description="Field of view: horizontal (PINHOLE) or of the image circle (OPENCV_FISHEYE, "
        "up to 200 deg). Used when 'params' is absent.",
        gt=0,
        le=math.radians(200) + 1e-9,
    )
    params: tuple[float, ...] | None = Field(
        None, description="Exact COLMAP parameters (fx, fy, cx, cy[, k1..k4]) in pixels."
    )
    frame_rate: Frequency = Field(description="Video frame rate (e.g. '30 Hz').", gt=0)
    shutter: Time = Field(0.01, description="Exposure time: the motion-blur interval.", ge=0)
    motion_blur: bool = Field(True, description="Blur over the shutter interval.")
    auto_exposure: bool = Field(True, description="Adjust the gain toward ae_target each frame.")
    ae_target: float = Field(0.18, description="Mean linear signal auto-exposure aims for.", gt=0)
    ae_time: Time = Field(0.3, description="Time constant of auto-exposure.", gt=0)
    gain: float = Field(
        1.0,
        description="Signal per radiance-second (1/(W m^-2 sr^-1 s)); the fixed gain without "
        "auto-exposure.",
        gt=0,
    )
    noise: bool = Field(True, description="Shot and read noise.")
    full_well: float = Field(8000, description="Electrons at saturation.", gt=0)
    read_noise: float = Field(3.0, description="Read noise in electrons (RMS).", ge=0)
    vignetting: float = Field(
        0.35, description="Relative fall-off of brightness at the image edge (0 = off).", ge=0, lt=1
    )
    calibration_error: Annotated[float, Field(ge=0, le=0.1)] | NominalError = Field(
        0.0,
        description="How far the nominal camera (observed/camera.json) is from the true one "
        "(truth/camera.json): a number e is the σ of relative focal errors, of principal-point "
        "errors as a fraction of the image size, and 0.1 e of fisheye distortion errors; a "
        "table gives each (see NominalError).",
    )
    stitch: Stitch | None = Field(
        None,
        description="EQUIRECTANGULAR only: render it as two stitched back-to-back fisheyes "
        "(seam and parallax errors) instead of an ideal single-centre panorama.",
    )
    calibration_clip: CalibrationClip | None = Field(
        None,
        description="Render a checkerboard calibration clip (observed/calibration/checkerboard/) "
        "through this camera, as an inspector films one before going into the pipe.",
    )

    @model_validator(mode="after")
    def _geometry(self) -> Camera:
        n_params = {"PINHOLE": 4, "OPENCV_FISHEYE": 8, "EQUIRECTANGULAR": 0}[self.model]
        if self.width % 2 or self.height % 2:
            raise ValueError("width and height must be even (H.264 4:2:0 video)")
        if self.stitch is not None and self.model != "EQUIRECTANGULAR":
            raise ValueError(f"'stitch' is for an EQUIRECTANGULAR camera, not {self.model}")
        if self.model == "EQUIRECTANGULAR":
            if self.calibration_clip is not None:
                raise ValueError(
                    "an EQUIRECTANGULAR camera takes no calibration_clip (a 360° camera's "
                    "stitching calibration is its maker's)"
                )
            if self.width != 2 * self.height:
                raise ValueError("an EQUIRECTANGULAR camera must be 2:1 (width = 2 * height)")
            if self.fov is not None or self.params:
                raise ValueError("an EQUIRECTANGULAR camera takes neither 'fov' nor 'params'")
            return self
        if (self.fov is None) == (self.params is None):
            raise ValueError(f"the {self.model} camera needs exactly one of 'fov' or 'params'")
        if self.params is not None and len(self.params) != n_params:
            raise ValueError(f"{self.model} takes {n_params} params, got {len(self.params)}")
        if self.model == "PINHOLE" and self.fov is not None and self.fov >= math.radians(170):
            raise ValueError("a PINHOLE field of view must be below 170 deg")
        return self


class Leds(_Model):
    """LEDs mounted on the probe; they move with it."""

    count: int = Field(0, description="Number of LEDs (0 = none).", ge=0)
    ring_radius: Length = Field(0.002, description="Radius of the ring they sit on.", ge=0)
    intensity: Intensity = Field(0.02, description="Radiant intensity of each LED on axis.", ge=0)
    beam_angle: Angle = Field(
        math.radians(120),
        description="Full cone angle of each beam; above 180 deg a lamp that shines all round.",
        gt=0,
        le=2 * math.pi + 1e-9,
    )
    pointing: Literal["forward", "radial"] = Field(
        "forward",
        description="'forward': along the optical axis (a ring around a lens); 'radial': "
        "outward from the ring (lights around a 360° camera).",
    )
    tilt: Angle = Field(0.0, description="Outward tilt (forward) or elevation (radial) of beams.")
    offset: Length = Field(0.0, description="Position of the ring ahead of the lens.")
    colour: tuple[float, float, float] = Field(
        (1.0, 0.95, 0.86), description="Linear RGB colour of the light (warm white)."
    )


class LaserCalibration(_Model):
    """A calibration clip of the laser (002): the probe on translation stages, co-linear
    with a 3D-printed reference pipe of known diameter with recesses at known places,
    stepped along its axis; rendered into observed/calibration/laser/."""

    diameter: Length = Field(description="Inner diameter of the reference pipe.", gt=0)
    length: Length = Field(0.12, description="Length of the reference pipe.", gt=0)
    recesses: int = Field(8, description="Recesses around the wall, one ring of them.", ge=0)
    recess_diameter: Length = Field(0.004, description="Diameter of each recess.", gt=0)
    recess_depth: Length = Field(0.001, description="Depth of each recess.", gt=0)
    recess_s: Length = Field(0.06, description="Position of the recess ring along the pipe.")
    start: Length = Field(0.01, description="Camera position along the pipe at frame 0.")
    step: Length = Field(0.0005, description="Stage step between frames.", gt=0)
    frames: int = Field(20, description="Frames of the clip.", ge=1)


class Laser(_Model):
    """A laser ring projector on the probe (002): a cone of light from an apex ahead of the
    lens (a plane square to the axis at 180 deg), rendered by Mitsuba, moving with the probe.
    Its actual geometry (with the misalignment) goes to truth/laser.json, the nominal one
    (none) to observed/laser.json."""

    baseline: Length = Field(
        description="Apex of the light cone ahead of the camera centre along the optical axis.",
        gt=0,
    )
    opening_angle: Angle = Field(
        math.pi,
        description="Full opening angle α of the light cone; 180 deg is a plane square to "
        "the laser axis (002).",
        ge=math.radians(20),
        lt=2 * math.pi - math.radians(20),
    )
    stripe_width: Length = Field(
        0.0003,
        description="Full width at half maximum of the stripe across it, on the nominal wall "
        "(sets the sheet's angular thickness, Gaussian across it).",
        gt=0,
    )
    power: Power = Field(0.005, description="Optical power of the whole ring.", gt=0)
    colour: tuple[float, float, float] = Field(
        (1.0, 0.0, 0.0), description="Linear RGB colour of the light (red)."
    )
    wavelength: Length = Field(650e-9, description="Wavelength, recorded in laser.json.", gt=0)
    pitch: Angle = Field(
        0.0, description="Mounting misalignment: the laser axis turned about the camera x axis."
    )
    yaw: Angle = Field(0.0, description="Mounting misalignment: then about the camera y axis.")
    offset: tuple[Length, Length] = Field(
        (0.0, 0.0),
        description="Mounting misalignment: the apex off the optical axis along camera x "
        "(right) and y (down).",
    )
    leds: bool = Field(
        True,
        description="Whether the probe's LEDs are on with the laser; false renders the stripe "
        "alone (dim them instead with probe.leds.intensity).",
    )
    calibration: LaserCalibration | None = Field(
        None, description="Render a calibration clip in a reference pipe as well."
    )


class Probe(_Model):
    """The inspection probe: camera, lights, how the camera sits and what carries it."""

    camera: Camera = Field(description="The camera model and its image formation.")
    leds: Leds = Field(default_factory=Leds, description="Lights on the probe.")
    mount: Literal["axial", "transverse"] = Field(
        "axial",
        description="'axial': optical axis along +s, image up toward θ = 0; 'transverse': "
        "camera upright across the pipe axis (a 360° camera hanging in a shaft).",
    )
    radius: Length = Field(0.002, description="Radius of the probe head (clearance check).", gt=0)
    platform: Literal["none", "pole", "rope", "crawler"] = Field(
        "none", description="What carries the camera; it is rendered and moves with the probe."
    )
    platform_size: Length = Field(0.01, description="Pole/rope radius or crawler half-width.", gt=0)
    laser: Laser | None = Field(None, description="A laser ring projector (a profiler, 002).")


# --------------------------------------------------------------------------- motion


class Band(_Model):
    """One band of shake or sway: random motion with energy between two frequencies."""

    frequencies: tuple[Frequency, Frequency] = Field(description="Lowest and highest frequency.")
    translation: Length = Field(0.0, description="RMS displacement across the pipe axis.", ge=0)
    rotation: Angle = Field(0.0, description="RMS rotation about each axis across the view axis.")
    roll: Angle = Field(0.0, description="RMS rotation about the optical axis.", ge=0)
    axial: Length = Field(0.0, description="RMS displacement along the pipe axis.", ge=0)

    @model_validator(mode="after")
    def _order(self) -> Band:
        if not 0 < self.frequencies[0] <= self.frequencies[1]:
            raise ValueError("frequencies must be [low, high] with 0 < low <= high")
        return self


class Bumps(_Model):
    """A crawler rolling over joints: a vertical jolt every `spacing` along s."""

    spacing: Length = Field(gt=0, description="Distance between bumps along s.")
    height: Length = Field(gt=0, description="Height of each jolt.")
    length: Length = Field(0.02, gt=0, description="Length of pipe over which a jolt acts.")


class Motion(_Model):
    """How the probe travels: along the centreline with speed changes, offset, tilt and shake,
    or in a robot's exact steps."""

    kind: Literal["push", "steps"] = Field(
        "push",
        description="'push': continuous travel along the centreline at `speed` (by hand, a "
        "crawler); 'steps': a robot advances the probe by `step` along its first optical axis "
        "and stops for each frame (002): one frame per step, no blur, no shake.",
    )
    start: Length = Field(0.0, description="Position along s of the first frame.", ge=0)
    length: Length | None = Field(None, description="Distance travelled.", gt=0)
    duration: Time | None = Field(None, description="Duration of the video.", gt=0)
    speed: Speed | None = Field(
        None, description="Mean speed along the centreline ('push': required).", gt=0
    )
    step: Length | None = Field(
        None, description="Robot step along the optical axis ('steps': required).", gt=0
    )
    speed_variation: float = Field(
        0.0,
        description="Speed stays within mean × (1 ± this); 1 is stop-and-go.",
        ge=0,
        le=1,
    )
    speed_period: Time = Field(2.0, description="Typical period of the speed changes.", gt=0)
    offset: Length = Field(0.0, description="Mean distance of the camera from the axis.", ge=0)
    offset_angle: Angle = Field(math.pi, description="θ toward which the camera is offset.")
    drift: Length = Field(
        0.0, description="Largest excursion of slow wandering from the offset.", ge=0
    )
    drift_period: Time = Field(8.0, description="Typical period of that wandering.", gt=0)
    tilt: Angle = Field(0.0, description="Angle between optical axis and centreline.", ge=0)
    tilt_angle: Angle = Field(math.pi, description="θ toward which the optical axis tilts.")
    roll: Angle = Field(0.0, description="Roll of the camera about its axis at the start.")
    roll_drift: Angle = Field(0.0, description="Largest slow change of roll.", ge=0)
    shake: list[Band] = Field(default_factory=list, description="Shake and sway bands.")
    bumps: Bumps | None = Field(None, description="Jolts of a crawler over joints.")

    @model_validator(mode="after")
    def _extent(self) -> Motion:
        if self.kind == "steps":
            return self._steps()
        if (self.length is None) == (self.duration is None):
            raise ValueError("give exactly one of 'length' or 'duration'")
        if self.speed is None:
            raise ValueError("speed: required field is missing")
        if self.step is not None:
            raise ValueError("step: only a 'steps' motion takes a step")
        return self

    def _steps(self) -> Motion:
        if self.step is None:
            raise ValueError("step: a 'steps' motion needs its step (e.g. '0.5 mm')")
        if self.length is None or self.duration is not None or self.speed is not None:
            raise ValueError("a 'steps' motion takes 'length' and 'step', not duration or speed")
        # A robot's stops are exact: none of the hand-held wandering applies.
        for name in ("speed_variation", "drift", "roll_drift"):
            if getattr(self, name):
                raise ValueError(f"{name}: a 'steps' motion has no {name}")
        if self.shake or self.bumps is not None:
            raise ValueError("a 'steps' motion has no shake or bumps")
        return self

    def step_count(self) -> int:
        """Frames of a 'steps' motion: one at the start and one after each step."""
        return int(math.floor(self.length / self.step + 1e-9)) + 1

    def travel(self) -> float:
        if self.kind == "steps":
            return (self.step_count() - 1) * self.step
        return self.length if self.length is not None else self.speed * self.duration

    def total_duration(self) -> float:
        return self.duration if self.duration is not None else self.length / self.speed


# --------------------------------------------------------------------------- rest


class Environment(_Model):
    """Light from outside the pipe."""

    daylight: Radiance = Field(
        0.0, description="Sky radiance at the open start of the pipe (a shaft opening).", ge=0
    )
    ambient: Radiance = Field(
        0.0, description="Radiance of the surroundings seen through holes and open ends.", ge=0
    )


NO_ROULETTE = 64  # an rr_depth beyond every max_depth


class Render(_Model):
    """Rendering settings."""

    spp: int = Field(16, description="Samples per pixel.", ge=1, le=4096)
    max_depth: int = Field(3, description="Longest light path (3 = one interreflection).", ge=2)
    rr_depth: int | None = Field(
        None,
        description="Path depth from which Russian roulette may end a path, weighting those "
        "it keeps (Mitsuba's rr_depth; 1: from the first bounce, which only the "
        "interreflected light pays for in noise; larger than max_depth: never). Default: "
        "1 where a denoiser takes that noise out, else never. The laser's pass never uses it.",
        ge=1,
    )
    frames: int | None = Field(None, description="Render only the first N frames.", ge=1)
    depth: bool = Field(False, description="Write per-frame truth depth (distance along rays).")
    denoise: Literal["none", "oidn"] = Field(
        "none",
        description="Denoise the rendered radiance before the camera's own noise: 'oidn' "
        "(Intel Open Image Denoise, guided by the first hit's albedo and normal; the "
        "laser's pass is left as rendered).",
    )

    @property
    def roulette_depth(self) -> int:
        """rr_depth as the lit pass uses it (NO_ROULETTE: never)."""
        if self.rr_depth is not None:
            return self.rr_depth
        # Without a denoiser the roulette's extra noise stays in the frame: on `tiny` at
        # 4 spp the classic pipeline registered 7 of 20 frames with it, 20 without.
        return 1 if self.denoise != "none" else NO_ROULETTE


class Spec(_Model):
    """A complete scene: pipe, wall, contents, defects, probe, motion, lights, rendering, seed."""

    name: str = Field(description="Short name of the scene.", min_length=1)
    description: str = Field("", description="One line saying what the scene is.")
    seed: int = Field(0, description="Seed of every random choice.", ge=0)
    pipe: Pipe = Field(description="Cross-section, centreline and ends.")
    wall: Wall = Field(description="Wall material and atlas.")
    deposits: list[Deposit] = Field(default_factory=list, description="Sediment, grease, scale.")
    water: Water | None = Field(None, description="Standing water.")
    leaves: Leaves | None = Field(None, description="Leaves on the bottom.")
    defects: list[Defect] = Field(default_factory=list, description="Defects, by `type`.")
    probe: Probe = Field(description="Camera, LEDs, mount and platform.")
    motion: Motion = Field(description="The probe's travel.")
    environment: Environment = Field(default_factory=Environment, description="Outside light.")
    render: Render = Field(default_factory=Render, description="Rendering settings.")
    tolerance: Length | None = Field(
        None,
        description="Tolerance τ of the geometry scores (precision, recall, F-score); "
        "unset: 1 % of the pipe's size.",
        gt=0,
    )

    @model_validator(mode="after")
    def _consistent(self) -> Spec:
        length = self.pipe.length()
        m = self.motion
        if m.start + m.travel() > length + 1e-9:
            raise ValueError(
                f"motion: start + travel ({(m.start + m.travel()) * 1e3:g} mm) runs past the pipe "
                f"end ({length * 1e3:g} mm)"
            )
        # The camera must stay inside the pipe with its shake and offsets.
        excursion = m.offset + m.drift + 3 * sum(b.translation for b in m.shake)
        room = self.pipe.min_half_size() - self.probe.radius
        if excursion > room:
            raise ValueError(
                f"motion: offset + drift + 3x shake ({excursion * 1e3:.3g} mm) leaves the probe "
                f"(radius {self.probe.radius * 1e3:g} mm) outside the pipe "
                f"(half size {self.pipe.min_half_size() * 1e3:g} mm)"
            )
        for i, d in enumerate(self.defects):
            if d.s > length:
                raise ValueError(f"defects[{i}]: s lies beyond the pipe end ({length * 1e3:g} mm)")
        for i, d in enumerate(self.deposits):
            if d.s_end > length + 1e-9:
                raise ValueError(f"deposits[{i}]: s_end lies beyond the pipe end")
        if self.environment.daylight > 0 and self.pipe.start != "open":
            raise ValueError("environment.daylight needs an open pipe start")
        if self.probe.platform == "crawler" and self.probe.mount != "axial":
            raise ValueError("probe.platform: a crawler carries an 'axial' camera")
        if self.probe.laser is not None:
            if self.probe.mount != "axial":
                raise ValueError("probe.laser: a laser ring needs an 'axial' mount")
            problem = laser_wall_check(self)
            if problem:
                raise ValueError(problem)
        return self

    def spec_hash(self) -> str:
        """Hash of the resolved spec: same hash, same dataset."""
        # Fields at their "absent" value are left out, so scenes from before them keep
        # their hash.
        data = self.model_dump(mode="json", exclude=self._new_defaults())
        blob = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def _new_defaults(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.tolerance is None:
            out["tolerance"] = True
        if self.pipe.ovality == 0 and self.pipe.ovality_angle == 0:
            out["pipe"] = {"ovality": True, "ovality_angle": True}
        if self.probe.laser is None:
            out["probe"] = {"laser": True}
        if self.motion.kind == "push" and self.motion.step is None:
            out["motion"] = {"kind": True, "step": True}
        return out


# --------------------------------------------------------------------------- loading


_UNION_TAGS = {"straight", "bend", "reducer", "hole", "slot", "crack", "pit", "corrosion", "dent"}
_LEADING_PATH = re.compile(r"^([a-z_]+(?:\[\d+\])?(?:\.[a-z_]+(?:\[\d+\])?)*): (.*)$")


def _field_path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in _UNION_TAGS or not part.isidentifier() or part in ("float", "int", "str"):
            continue  # union tags and member types add nothing for the reader
        else:
            out += f".{part}" if out else part
    return out


def format_validation_error(source: str, err: ValidationError) -> str:
    """One line naming the file, the field path and what was expected."""
    messages: dict[str, list[str]] = {}
    for e in err.errors():
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"] == "missing":
            msg = "required field is missing"
        path = _field_path(tuple(e["loc"]))
        # Model validators report "field: problem"; fold the field into the path.
        m = _LEADING_PATH.match(msg)
        if m:
            path = f"{path}.{m.group(1)}" if path else m.group(1)
            msg = m.group(2)
        messages.setdefault(path or "(top level)", []).append(msg)
    path, msgs = next(iter(messages.items()))
    more = f" (and {len(messages) - 1} more problems)" if len(messages) > 1 else ""
    return f"{source}: {path}: {', or '.join(dict.fromkeys(msgs))}{more}"


def parse_spec(data: dict[str, Any], source: str = "<spec>") -> Spec:
    """Validate a spec dict; errors become a one-line SpecError."""
    try:
        return Spec.model_validate(data)
    except ValidationError as err:
        raise SpecError(format_validation_error(source, err)) from None


def resolve_scene_path(scene: str | Path) -> Path:
    """A preset name (``tiny``) or a path to a TOML file."""
    path = Path(scene)
    preset = SCENES_DIR / f"{scene}.toml"
    if path.is_dir() and preset.is_file() and path.suffix != ".toml":
        # A folder named like a preset (a dataset rendered into ./tiny) is not a scene file.
        return preset
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise SpecError(f"{path}: no such scene file")
        return path
    if not preset.is_file():
        names = ", ".join(p.stem for p in sorted(SCENES_DIR.glob("*.toml")))
        raise SpecError(f"{scene}: not a scene file nor a preset (presets: {names})")
    return preset


def read_spec_dict(scene: str | Path) -> tuple[dict[str, Any], Path]:
    path = resolve_scene_path(scene)
    try:
        return tomllib.loads(path.read_text()), path
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None


def load_spec_source(scene: str | Path, **overrides: Any) -> tuple[Spec, dict[str, Any]]:
    """Load and validate a scene (preset name or TOML path) with command-line overrides.

    Returns the spec and the source dict it was validated from (units and all), which
    is what a dataset's metadata.json records.
    """
    data, path = read_spec_dict(scene)
    apply_overrides(data, **overrides)
    return parse_spec(data, str(path)), data


def load_spec(scene: str | Path, **overrides: Any) -> Spec:
    return load_spec_source(scene, **overrides)[0]


def apply_overrides(
    data: dict[str, Any],
    *,
    frames: int | None = None,
    resolution: tuple[int, int] | None = None,
    spp: int | None = None,
    seed: int | None = None,
    depth: bool | None = None,
    changes: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Command-line overrides on a spec dict (before validation); returns the dict.

    `changes`: dotted field → value (`parse_spec_changes`), set before the others, and
    validated with the whole spec (an unknown field is an error naming its path). A new
    resolution keeps the lens: explicit COLMAP params are scaled with the image.
    """
    for dotted, value in (changes or {}).items():
        set_dotted(data, dotted, value)
    if frames is not None:
        set_dotted(data, "render.frames", frames)
    if spp is not None:
        set_dotted(data, "render.spp", spp)
    if seed is not None:
        data["seed"] = seed
    if depth is not None:
        set_dotted(data, "render.depth", depth)
    if resolution is not None:
        cam = data.setdefault("probe", {}).setdefault("camera", {})
        width, height = resolution
        if cam.get("params"):
            sx, sy = width / cam["width"], height / cam["height"]
            p = list(cam["params"])
            p[0], p[1], p[2], p[3] = p[0] * sx, p[1] * sy, p[2] * sx, p[3] * sy
            cam["params"] = p
        cam["width"], cam["height"] = width, height
    return data


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set a field by its dotted path; a number picks an entry of an array of tables
    (`motion.shake.0.translation`)."""
    node: Any = data
    *parents, leaf = dotted.split(".")
    for key in [*parents, leaf]:
        if isinstance(node, list) and not (key.isdigit() and int(key) < len(node)):
            raise SpecError(f"{dotted}: {key!r} is not an entry of the {len(node)} there")
        if not isinstance(node, dict | list):
            raise SpecError(f"{dotted}: a value stands before {key!r}, not a table of fields")
        if key == leaf:
            break
        node = node[int(key)] if isinstance(node, list) else node.setdefault(key, {})
    if isinstance(node, list):
        node[int(leaf)] = value
    else:
        node[leaf] = value


def parse_spec_changes(items: list[str]) -> dict[str, Any]:
    """`--set FIELD.PATH=VALUE` items of a scene (VALUE as JSON, else text: "2 mm" stays a
    quantity) as apply_overrides' changes."""
    out: dict[str, Any] = {}
    for item in items:
        dotted, eq, text = item.partition("=")
        if not (eq and dotted) or any(not part for part in dotted.split(".")):
            raise SpecError(f"--set {item!r}: expected FIELD.PATH=VALUE, e.g. wall.richness=0.2")
        try:
            out[dotted] = json.loads(text)
        except json.JSONDecodeError:
            out[dotted] = text
    return out
