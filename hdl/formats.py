"""Word formats shared by the FPGA cores and the DSP/firmware models: the one home of every width.

Command word
    ``SQ1.15``: signed 16 bits, 15 fraction bits. ``-2**15`` .. ``2**15 - 1`` maps to
    ``-1.0`` .. ``+1 - 2**-15`` of full scale; full scale is ``±10 V`` at the DAC output.
DAC code
    The AD5754R in its ±10 V range with two's complement coding takes the command word bit for bit;
    :func:`dac_code` gives the 16-bit unsigned pattern that goes on the wire.
PWM duty
    duty fraction = ``|command| / 2**15``, the sign drives DIR (1 = negative).
Position
    x4 quadrature count, signed 32 bits, wraps modulo ``2**32``.
Bus
    Wishbone B4 classic, 32-bit data, word addresses.
"""

from __future__ import annotations

from deltaservo.common.bits import sign_extend

__all__ = [
    "COMMAND_BITS",
    "COMMAND_FRAC_BITS",
    "COMMAND_MIN",
    "COMMAND_MAX",
    "COMMAND_FULL_SCALE_V",
    "DAC_CODE_BITS",
    "POSITION_BITS",
    "BUS_DATA_BITS",
    "FormatError",
    "volts_to_command",
    "command_to_volts",
    "dac_code",
    "dac_code_to_command",
    "pwm_duty_fraction",
    "wrap_position",
]

#: width of the per-axis command word (SQ1.15)
COMMAND_BITS = 16
#: fraction bits of the command word
COMMAND_FRAC_BITS = 15
COMMAND_MIN = -(1 << (COMMAND_BITS - 1))
COMMAND_MAX = (1 << (COMMAND_BITS - 1)) - 1
#: volts at command = -1.0 (magnitude of full scale)
COMMAND_FULL_SCALE_V = 10.0
#: AD5754R data word width
DAC_CODE_BITS = 16
#: quadrature position counter width (x4 counts, wraps)
POSITION_BITS = 32
#: Wishbone data width
BUS_DATA_BITS = 32


class FormatError(ValueError):
    """A value that does not fit a word format."""


def volts_to_command(volts: float, *, saturate: bool = True) -> int:
    """Command word (SQ1.15 integer) for an output of ``volts`` (V).

    Rounds to nearest (ties away from zero) and saturates to ``COMMAND_MIN..COMMAND_MAX``
    (``-10 V .. +10 V - 1 LSB``, 1 LSB = 10 V / 2**15 ≈ 305 µV). With ``saturate=False`` a value
    outside the range raises :class:`FormatError`.
    """
    scaled = volts / COMMAND_FULL_SCALE_V * (1 << COMMAND_FRAC_BITS)
    if scaled != scaled:  # NaN
        raise FormatError(f"volts must be a number, not {volts!r}")
    code = int(scaled + 0.5) if scaled >= 0 else -int(-scaled + 0.5)
    if COMMAND_MIN <= code <= COMMAND_MAX:
        return code
    if not saturate:
        raise FormatError(f"volts must be within ±{COMMAND_FULL_SCALE_V:g} V, not {volts!r}")
    return max(COMMAND_MIN, min(COMMAND_MAX, code))


def _check_command(command: int) -> int:
    if not isinstance(command, int) or not COMMAND_MIN <= command <= COMMAND_MAX:
        raise FormatError(f"command must be an integer in {COMMAND_MIN}..{COMMAND_MAX}, not {command!r}")
    return command


def command_to_volts(command: int) -> float:
    """Output voltage (V) of a command word; exact (``command · 10 / 2**15``)."""
    return _check_command(command) * COMMAND_FULL_SCALE_V / (1 << COMMAND_FRAC_BITS)


def dac_code(command: int) -> int:
    """AD5754R 16-bit data pattern (two's complement coding, ±10 V range) of a command word."""
    return _check_command(command) & ((1 << DAC_CODE_BITS) - 1)


def dac_code_to_command(code: int) -> int:
    """Inverse of :func:`dac_code`: the signed command word of a 16-bit DAC pattern."""
    if not isinstance(code, int) or not 0 <= code < (1 << DAC_CODE_BITS):
        raise FormatError(f"dac code must be an integer in 0..{(1 << DAC_CODE_BITS) - 1}, not {code!r}")
    return sign_extend(code, DAC_CODE_BITS)


def pwm_duty_fraction(command: int) -> tuple[float, int]:
    """``(duty, dir)`` of a command word: duty = ``|command| / 2**15`` in ``0..1``, dir = 1 if negative."""
    _check_command(command)
    return abs(command) / (1 << COMMAND_FRAC_BITS), int(command < 0)


def wrap_position(count: int) -> int:
    """A count wrapped to the signed 32-bit position register (what the hardware shows)."""
    return sign_extend(count, POSITION_BITS)
