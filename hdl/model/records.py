"""What the core models share: the output records, the input error and the word limits."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ModelInputError",
    "DacUpdate",
    "DacFrame",
    "PwmLoad",
    "SYNC_STAGES",
    "U32_MASK",
    "U16_MAX",
    "NEVER",
    "check_cycle",
]

#: synchroniser flip-flops on every raw input (encoder pins, e-stop)
SYNC_STAGES = 2

#: 32-bit counters wrap (positions, sequence numbers) or saturate (edge timers) here
U32_MASK = (1 << 32) - 1
#: 16-bit event counters saturate here
U16_MAX = (1 << 16) - 1
#: "no such cycle": a cycle later than any other
NEVER = float("inf")


class ModelInputError(ValueError):
    """An input the model cannot take: out of time order, out of range or against the bus rules."""


def check_cycle(name: str, cycle: object, earliest: int) -> None:
    """Raise :class:`ModelInputError` unless ``cycle`` is an integer (not a bool) >= ``earliest``."""
    if isinstance(cycle, bool) or not isinstance(cycle, int) or cycle < earliest:
        raise ModelInputError(f"{name} cycle must be an integer >= {earliest}, not {cycle!r}")


@dataclass(frozen=True)
class DacUpdate:
    """One DAC update: ``start`` served in ``start_cycle``, ``ldac_n`` low from ``ldac_cycle``."""

    start_cycle: int
    ldac_cycle: int  # every channel's output changes in this cycle, all at once
    dac: int  # AD5754R number (channel k of DAC j is axis 4j + k)
    codes: tuple[int, ...]  # signed SQ1.15 per channel (0 while safe)


@dataclass(frozen=True)
class DacFrame:
    """One 24-bit SPI frame of DAC ``dac`` whose ``sync_n`` goes low in ``sync_cycle``."""

    sync_cycle: int
    dac: int
    word: int  # the 24-bit frame (:func:`deltaservo.hdl.dac.frame_word`)


@dataclass(frozen=True)
class PwmLoad:
    """Compare set loaded at a period boundary; ``cycle`` is the first cycle of the new period."""

    cycle: int
    top_cycles: int  # half the new period in clocks (counter top); 1 while off
    off: bool  # PWM_TOP_CYCLES was 0: every output held low
    compares: tuple[int, ...]  # per axis |duty| * top_cycles >> 15, in clocks
    signs: tuple[int, ...]  # per axis 1 = negative duty (``dir`` pin high)
