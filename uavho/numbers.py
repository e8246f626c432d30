"""Numbers as uavho reads them from text — options, CSV and TOML-less inputs alike: ASCII digits
only. Python's ``float`` also reads ``4_0`` and the digits of other scripts (``٣``, ``４``),
which no one writes as a number in a data file; taken silently, ``-6_0`` would become −60 dBm.
Light on purpose: the CLI's start-up reads it."""

from __future__ import annotations

import re

#: a float written in ASCII: digits, a point, an exponent; inf, infinity and nan in any case
FLOAT_TEXT = re.compile(r"[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|inf|infinity|nan)",
                        re.ASCII | re.IGNORECASE)


def read_float(text: str) -> float:
    """``float(text)`` (surrounding spaces allowed) for a number written in ASCII; ValueError
    for anything else, including what ``float`` alone would take (``4_0``, ``٣``)."""
    t = text.strip()
    if not FLOAT_TEXT.fullmatch(t):
        raise ValueError(f"not a number: {text!r}")
    return float(t)
