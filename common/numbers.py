"""Number validation with one set of one-line messages, used by every layer.

:func:`require_int` accepts an ``int`` that is not a ``bool``; :func:`require_number` a finite
``int`` or ``float`` (not a ``bool``). Both check an explicit range and raise ``error`` (default
:class:`ValueError`) with a message naming ``name`` as the user wrote it (an option ``--duration``,
a key ``drive.gear_ratio``, an argument ``n_axes``), the range and the value::

    n_axes must be an integer in 1..8, not 0
    n_axes must be an integer >= 1, not 2.0
    --duration must be a number in (0, 1], not 100
    drive.gear_ratio must be a finite number in (0, 1000], not inf
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["is_int", "require_int", "require_number", "int_range_text", "number_range_text"]


def is_int(x: object) -> bool:
    """Whether ``x`` is an ``int`` and not a ``bool``."""
    return isinstance(x, int) and not isinstance(x, bool)


def _show(x: float) -> str:
    """A bound as a user would write it: ``1000`` not ``1000.0``, ``0.001``, ``1e-05``; six
    significant digits for a derived bound such as ``clk_hz / 2**32``."""
    if isinstance(x, int):
        return str(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else f"{x:.6g}"


def int_range_text(lo: int | None, hi: int | None) -> str:
    """``"in 1..8"``, ``">= 1"``, ``"<= 8"`` or ``""``."""
    if lo is not None and hi is not None:
        return f"in {lo}..{hi}"
    if lo is not None:
        return f">= {lo}"
    return f"<= {hi}" if hi is not None else ""


def number_range_text(
    lo: float | None, hi: float | None, lo_open: bool = False, hi_open: bool = False
) -> str:
    """``"in (0, 1]"``, ``"> 0"``, ``">= 0"``, ``"< 1"`` or ``""`` (interval notation)."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{_show(lo)}, {_show(hi)}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_show(lo)}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {_show(hi)}"
    return ""


def _message(name: str, kind: str, rng: str, value: Any) -> str:
    shown = repr(float(value)) if isinstance(value, float) else repr(value)  # np.float64(1.0) -> 1.0
    return f"{name} must be {kind}{' ' + rng if rng else ''}, not {shown}"


def require_int(
    name: str,
    value: Any,
    lo: int | None = None,
    hi: int | None = None,
    *,
    error: type[Exception] = ValueError,
) -> int:
    """``value`` if it is an int (not a bool) in ``lo..hi`` (both inclusive, ``None``: unbounded);
    otherwise raise ``error("<name> must be an integer in lo..hi, not <value>")``."""
    if not is_int(value) or (lo is not None and value < lo) or (hi is not None and value > hi):
        raise error(_message(name, "an integer", int_range_text(lo, hi), value))
    return int(value)


def require_number(
    name: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    error: type[Exception] = ValueError,
) -> float:
    """``float(value)`` if ``value`` is a finite int or float (not a bool) within the interval
    from ``lo`` to ``hi`` (closed unless ``lo_open``/``hi_open``; ``None``: unbounded);
    otherwise raise ``error`` with one line naming ``name``, the range and the value (and saying
    "finite" for inf and nan)."""
    rng = number_range_text(lo, hi, lo_open, hi_open)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(_message(name, "a number", rng, value))
    if not math.isfinite(value):
        raise error(_message(name, "a finite number", rng, value))
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise error(_message(name, "a number", rng, value))
    if hi is not None and (value >= hi if hi_open else value > hi):
        raise error(_message(name, "a number", rng, value))
    return float(value)
