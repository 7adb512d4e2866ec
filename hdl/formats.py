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
SPI frame
    The host interface of a ``bus="spi"`` build: command and status words, field positions, and
    the bridge's timing contract (the frame and its derivation: :mod:`deltaservo.hdl.spi`, whose
    ``SpiBridge`` implements it; pure constants here so the firmware model may use them).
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
    "WORD_BITS",
    "SYNC_STAGES",
    "EDGE_LATENCY_CYCLES",
    "REQUEST_LATENCY_CYCLES",
    "MISO_VALID_CYCLES",
    "SCLK_MIN_PERIOD_CYCLES",
    "SCLK_MIN_LEVEL_CYCLES",
    "CS_LEAD_MIN_CYCLES",
    "CS_HIGH_MIN_CYCLES",
    "STATUS_SYNC",
    "MAX_BURST_WORDS",
    "ADDRESS_BITS",
    "CMD_READ_BIT",
    "CMD_COUNT_SHIFT",
    "CMD_ADDRESS_SHIFT",
    "STATUS_FRAME_ERROR_BIT",
    "STATUS_BUS_ERROR_BIT",
    "SpiFrameError",
    "command_word",
    "max_sclk_hz",
    "check_sclk",
    "request_rise_index",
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


# --- SPI frame (hdl/spi.py) ----------------------------------------------------------------
#: bits per SPI word (command, status and data alike)
WORD_BITS = BUS_DATA_BITS
#: synchroniser flops on SCLK, MOSI and CS̄
SYNC_STAGES = 2
#: pin level in cycle r -> the bridge acts on it in cycle r + EDGE_LATENCY_CYCLES
EDGE_LATENCY_CYCLES = SYNC_STAGES
#: SCLK rising pin in cycle r -> a Wishbone request it triggers starts in cycle r + 3
REQUEST_LATENCY_CYCLES = EDGE_LATENCY_CYCLES + 1
#: worst case from an asynchronous SCLK edge to MISO changed: sampling phase (1) + metastability (1)
#: + second stage (1) + registered action (1)
MISO_VALID_CYCLES = SYNC_STAGES + 2
#: half the SCLK period for the bridge, the other half for pads, board and master setup
SCLK_MIN_PERIOD_CYCLES = 2 * MISO_VALID_CYCLES
#: SCLK high and low times: each level sampled at least twice even when one sample is metastable
SCLK_MIN_LEVEL_CYCLES = SYNC_STAGES + 1
#: CS̄ falling to the first SCLK rising: MISO_VALID_CYCLES + the master's pad/setup half
CS_LEAD_MIN_CYCLES = SCLK_MIN_PERIOD_CYCLES
#: CS̄ high between frames
CS_HIGH_MIN_CYCLES = 4
#: bits [31:24] of the status word
STATUS_SYNC = 0xA5
#: field widths and positions of the command word
MAX_BURST_WORDS = 255
ADDRESS_BITS = 8
CMD_READ_BIT = 31
CMD_COUNT_SHIFT = 16
CMD_ADDRESS_SHIFT = 8
STATUS_FRAME_ERROR_BIT = 0
STATUS_BUS_ERROR_BIT = 1


class SpiFrameError(ValueError):
    """A command field or SCLK rate outside the bridge's contract (one-line message)."""


def command_word(read: bool, address: int, count: int) -> int:
    """The command word of a frame: ``read`` (else write), first word ``address`` (0..255),
    ``count`` data words (0..:data:`MAX_BURST_WORDS`)."""
    for name, v, hi in (("address", address, (1 << ADDRESS_BITS) - 1), ("count", count, MAX_BURST_WORDS)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
            raise SpiFrameError(f"{name} must be an integer in 0..{hi}, not {v!r}")
    return (int(bool(read)) << CMD_READ_BIT) | (count << CMD_COUNT_SHIFT) | (address << CMD_ADDRESS_SHIFT)


def max_sclk_hz(clk_hz: float) -> float:
    """Highest SCLK the bridge supports at ``clk_hz``: clk / :data:`SCLK_MIN_PERIOD_CYCLES`."""
    if isinstance(clk_hz, bool) or not isinstance(clk_hz, (int, float)) or not clk_hz > 0:
        raise SpiFrameError(f"clk_hz must be > 0, not {clk_hz!r}")
    return clk_hz / SCLK_MIN_PERIOD_CYCLES


def check_sclk(clk_hz: float, sclk_hz: float) -> None:
    """SpiFrameError naming ``sclk_hz`` when it exceeds :func:`max_sclk_hz`."""
    limit = max_sclk_hz(clk_hz)
    if isinstance(sclk_hz, bool) or not isinstance(sclk_hz, (int, float)) or not 0 < sclk_hz <= limit:
        raise SpiFrameError(
            f"sclk_hz must be in (0, {limit:g}] (clk_hz / {SCLK_MIN_PERIOD_CYCLES}) "
            f"at clk_hz={clk_hz:g}, not {sclk_hz!r}"
        )


def request_rise_index(read: bool, word: int) -> int:
    """Index (0-based, from CS̄ falling) of the SCLK rising edge whose action raises the Wishbone
    request of data word ``word`` (1-based) of a frame; the request starts
    :data:`REQUEST_LATENCY_CYCLES` after that edge's pin cycle."""
    if isinstance(word, bool) or not isinstance(word, int) or not 1 <= word <= MAX_BURST_WORDS:
        raise SpiFrameError(f"word must be an integer in 1..{MAX_BURST_WORDS}, not {word!r}")
    if read:
        return WORD_BITS - 1 - CMD_ADDRESS_SHIFT if word == 1 else WORD_BITS * (word - 2) + WORD_BITS - 1
    return WORD_BITS * word + WORD_BITS - 1
