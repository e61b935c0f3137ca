"""The one formatter of a value in a table cell: the terminal's, the HTML and PDF reports', and the CSV files'.

Every table benchcal shows or writes renders its cells through :func:`format_value`, so that one number
reads the same everywhere: to ``digits`` significant digits on the terminal and in the reports (a whole
number up to 1e15 in full, 10000 rather than 1e+04), with no
value (None, NaN) as an en dash, infinities as the sign and ∞, booleans as yes/no; and, in a CSV file
(``exact``), the shortest text that reads back as the same double, no value as an empty cell.
"""

from __future__ import annotations

import math
from typing import Any

#: What a cell with no value shows (None, or a NaN: a metric not reached, a margin not evaluated).
NO_VALUE = "–"  # noqa: RUF001 - an en dash for "no value"


def format_value(v: Any, digits: int = 4, *, exact: bool = False) -> str:
    """The text of one table cell.

    Parameters
    ----------
    v : object
        The value: a number, a boolean, None, a string, or an object with a ``text`` (a link).
    digits : int
        Significant digits of a float (not ``exact``).
    exact : bool
        For a file read by a program (CSV): a float's ``repr`` (NaN as ``nan``, infinities as ``inf``), None
        as an empty cell, a boolean as ``True``/``False``.

    Returns
    -------
    str
    """
    if exact:
        if v is None:
            return ""
        return repr(float(v)) if isinstance(v, float) else str(v)
    if v is None:
        return NO_VALUE
    if hasattr(v, "text") and not isinstance(v, str):
        return str(v.text)
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if math.isnan(v):
            return NO_VALUE
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"  # noqa: RUF001 - the minus sign
        if v.is_integer() and 10**digits <= abs(v) < 1e15:
            return f"{int(v)}"              # a whole number is not put in exponent form (10000, not 1e+04)
        return f"{v:.{digits}g}"
    if hasattr(v, "item") and not isinstance(v, int):        # a numpy scalar
        return format_value(v.item(), digits)
    return str(v)
