"""An FMU variable's declared min/max as the table of allowed values states
them.

FMI bounds are inclusive, so the project's FMUs declare an open bound as
the nearest double inside it (fit_min's (0, 1) as min="5e-324",
max="0.9999999999999999"). Printed as they are, such bounds read
4.94066e-324 and 1; :func:`range_text` turns them back into "(0, 1)". A
missing bound (None) reads -inf or inf.
"""

import math


def _open_at(x, towards):
    """The round number ``x`` is the nearest double to, on the side away
    from ``towards``; None if ``x`` is not such a declared open bound."""
    if x is None or not math.isfinite(x):
        return None
    edge = math.nextafter(x, towards)
    if edge == x or not math.isfinite(edge):
        return None
    # Open if one ulp on is a round number that reads shorter than x.
    round_edge = float(f"{edge:.6g}") == edge and len(repr(edge)) < len(repr(x))
    return edge if round_edge else None


def bound_text(x):
    """A bound for a message: short, exact for the usual round numbers."""
    if x is None:
        return "?"
    if x == math.inf:
        return "inf"
    if x == -math.inf:
        return "-inf"
    return f"{x:.6g}"


def range_text(lo, hi, unit=""):
    """``"(0, 1) 1"``-style text for the declared ``lo``/``hi`` (floats or
    None): an open bound declared as the nearest double reads open at its
    round number; None is an infinite (open) bound; ``unit`` follows if
    given (nothing for "1")."""
    lo_open = _open_at(lo, -math.inf)
    hi_open = _open_at(hi, math.inf)
    left = "(" if lo is None or lo == -math.inf or lo_open is not None else "["
    right = ")" if hi is None or hi == math.inf or hi_open is not None else "]"
    a = "-inf" if lo is None else bound_text(lo if lo_open is None else lo_open)
    b = "inf" if hi is None else bound_text(hi if hi_open is None else hi_open)
    tail = f" {unit}" if unit and unit != "1" else ""
    return f"{left}{a}, {b}{right}{tail}"
