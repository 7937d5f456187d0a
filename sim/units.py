"""Physical quantities in scene specs: strings with units, parsed into SI floats.

Scene specs are written by people, so every dimensional value carries its unit
(``"15 mm"``, ``"20 mm/s"``, ``"5 deg"``). A bare number where a unit is due is an
error: it is the commonest way to get a pipe a thousand times too big.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Annotated

import pint
from pydantic import BeforeValidator, PlainSerializer


@lru_cache(maxsize=1)
def registry() -> pint.UnitRegistry:
    # Our "px" (image pixels) replaces pint's typographic one, on purpose.
    ureg = pint.UnitRegistry(on_redefinition="ignore")
    # Atlas resolution is given in image pixels per length; pint's own "pixel" is a
    # printing unit, so a dimension of our own keeps "px/mm" unambiguous.
    ureg.define("image_pixel = [image_pixel] = px")
    ureg.define("fps = 1 / second")
    return ureg


# name -> (SI unit it is stored in, example for error messages)
DIMENSIONS: dict[str, tuple[str, str]] = {
    "length": ("m", "15 mm"),
    "angle": ("radian", "5 deg"),
    "time": ("s", "10 ms"),
    "frequency": ("Hz", "30 Hz"),
    "speed": ("m/s", "20 mm/s"),
    "intensity": ("W/sr", "0.05 W/sr"),
    "radiance": ("W/m**2/sr", "20 W/m^2/sr"),
    "resolution": ("px/m", "20 px/mm"),
    "power": ("W", "5 mW"),
}


def _a(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


def parse_quantity(value: object, kind: str) -> float:
    """Parse ``value`` (a string with a unit) into an SI float of the given kind.

    Raises ValueError with a message meant for the person who wrote the spec.
    """
    si_unit, example = DIMENSIONS[kind]
    if isinstance(value, bool) or not isinstance(value, str):
        raise ValueError(f"expected {_a(kind)} with a unit such as '{example}', got {value!r}")
    ureg = registry()
    try:
        q = ureg.Quantity(value)
    except Exception as exc:  # pint raises several unrelated types here
        raise ValueError(f"cannot read {value!r} as {_a(kind)} (e.g. '{example}'): {exc}") from None
    if not isinstance(q, pint.Quantity) or q.unitless:
        raise ValueError(f"expected {_a(kind)} with a unit such as '{example}', got {value!r}")
    if q.dimensionality != ureg.Quantity(1, si_unit).dimensionality:
        raise ValueError(f"expected {_a(kind)} such as '{example}', got {value!r}")
    magnitude = float(q.to(si_unit).magnitude)
    if not math.isfinite(magnitude):
        raise ValueError(f"expected a finite {kind} such as '{example}', got {value!r}")
    return magnitude


@dataclass(frozen=True)
class QuantityKind:
    """Marks a spec field as a quantity with a unit (read by the reference-page generator)."""

    kind: str

    @property
    def si_unit(self) -> str:
        return DIMENSIONS[self.kind][0]

    @property
    def example(self) -> str:
        return DIMENSIONS[self.kind][1]


def _quantity_type(kind: str) -> object:
    return Annotated[
        float,
        BeforeValidator(lambda value: parse_quantity(value, kind)),
        PlainSerializer(float),
        QuantityKind(kind),
    ]


Length = _quantity_type("length")
Angle = _quantity_type("angle")
Time = _quantity_type("time")
Frequency = _quantity_type("frequency")
Speed = _quantity_type("speed")
Intensity = _quantity_type("intensity")
Radiance = _quantity_type("radiance")
Resolution = _quantity_type("resolution")
Power = _quantity_type("power")
