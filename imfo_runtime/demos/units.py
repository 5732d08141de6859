"""Length units of motion-capture files: names, numbers of metres per unit, conversion.

A file's unit is a name (m, cm, mm, in, or ``cmu``: CMU's skeletons, whose ASF files say
"length 0.45", i.e. one unit is 1/0.45 inch = 0.0564 m) or, for anything else, the number of
metres one file unit is (``"0.05"``). Deciding a file's unit is
:func:`imfo_runtime.demos.skeleton.choose_units`'s job; this module only names and converts.
"""

from __future__ import annotations

import math

import numpy as np
from jaxtyping import Float

from imfo_runtime.errors import InputError

__all__ = ["CMU_UNIT", "UNIT_SCALE", "UNIT_WORDS", "parse_units", "to_metres", "unit_scale"]

CMU_UNIT = 0.0254 / 0.45
"""Metres per CMU skeleton unit (the ASF "length 0.45": a unit is 1/0.45 inch, 0.0564 m)."""

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "cmu": CMU_UNIT}
"""Metres per file unit, by name."""

UNIT_WORDS = {"m": "metres", "cm": "centimetres", "mm": "millimetres", "in": "inches",
              "cmu": "CMU's 0.45-inch convention (1 unit = 1/0.45 in = 0.0564 m)"}
"""Each named unit in words (what reports say)."""


def parse_units(value: str | float, *, source: str = "--units") -> str:
    """A unit as given (a :data:`UNIT_SCALE` name, or metres per file unit) in canonical text.

    Raises:
        InputError: naming ``source``, the value and what is allowed.
    """
    text = str(value).strip()
    if text.casefold() in UNIT_SCALE:
        return text.casefold()
    try:
        number = float(text)
    except ValueError:
        number = math.nan
    if not (math.isfinite(number) and 1e-5 <= number <= 10.0):
        raise InputError(f"{source}: value {value!r} is not a unit: m, cm, mm, in, cmu (CMU's "
                         "1/0.45 inch) or metres per file unit (a number in 1e-05..10)")
    return repr(number)


def unit_scale(units: str) -> float:
    """Metres per file unit of a unit :func:`parse_units` accepts ("cm" -> 0.01, "0.05" -> 0.05)."""
    text = parse_units(units, source="field 'units'")
    return UNIT_SCALE[text] if text in UNIT_SCALE else float(text)


def to_metres(values: Float[np.ndarray, "*shape"], units: str) -> Float[np.ndarray, "*shape"]:
    """``values`` in ``units`` (a name or metres per unit, :func:`unit_scale`) in metres (a new
    float64 array)."""
    return np.asarray(values, dtype=np.float64) * unit_scale(units)
