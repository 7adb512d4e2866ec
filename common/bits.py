"""Two's complement words."""

from __future__ import annotations

__all__ = ["sign_extend"]


def sign_extend(word: int, width: int) -> int:
    """The signed value of the low ``width`` bits of ``word`` (two's complement, ``width`` >= 1):
    in ``-2**(width-1) .. 2**(width-1) - 1``. Bits above ``width`` are ignored, so a register read
    as unsigned and a Python int wrapped to ``width`` bits give the same value."""
    word &= (1 << width) - 1
    return word - (1 << width) if word >> (width - 1) else word
