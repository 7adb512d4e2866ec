"""Where the firmware gets its reference sample each interrupt: streamed from the host over a
modelled link, or stored in DSP memory before the run. Both hand the controllers the same raw
samples (the host quantises them with each law's ``reference(...)``); they differ in DSP cost and
in how they can fail. Both are a :class:`ReferenceSource`.

A sample is a tuple with one controller reference (a NamedTuple of raw ints) per axis.

:class:`StreamedReference`
    The host sends one sample per strobe period over a serial link (``HostLink``: bit rate,
    32-bit words per axis, start-up lead of ``preload_samples``). Sample ``k`` has fully arrived
    at ``(k + 1 - preload_samples) · sample_time_s`` after the run starts; the interrupt of
    strobe ``k`` (at ``k · h``) finds it or records an **underrun** (the firmware then holds the
    previous sample: documented behaviour, reported, never silent). DSP cost per sample: one
    ``load`` per received word (receive FIFO read) plus one ``branch`` (FIFO level check).
:class:`StoredReference`
    The whole trajectory lies in DSP RAM (downloaded before the run): one ``load`` per word.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from deltaservo.common.numbers import require_int
from deltaservo.dsp.formats import QReference

if TYPE_CHECKING:
    from deltaservo.firmware_model.bus import Bus

__all__ = ["ReferenceError", "ReferenceSource", "HostLink", "StreamedReference", "StoredReference"]

#: one sample: a law's quantised reference per axis
Sample = Sequence[QReference]


class ReferenceSource(Protocol):
    """Hands the interrupt of strobe ``k`` its sample, charging its DSP cost on ``bus``."""

    def take(self, k: int, bus: Bus, strobe_time_s: float) -> Sample: ...


class ReferenceError(ValueError):
    """A bad link parameter or reference table (one-line message)."""


@dataclass(frozen=True)
class HostLink:
    """A host-to-DSP serial link: ``bit_rate_bps`` (> 0), ``bits_per_word`` on the wire per
    32-bit word (framing included, default 40: 4 bytes of 8N1), ``words_per_axis`` 32-bit words
    per axis and sample (>= 1), ``preload_samples`` samples the host sends before the run starts
    (>= 0)."""

    bit_rate_bps: float = 10e6
    bits_per_word: int = 40
    words_per_axis: int = 3
    preload_samples: int = 2

    def __post_init__(self) -> None:
        if (
            isinstance(self.bit_rate_bps, bool)
            or not isinstance(self.bit_rate_bps, (int, float))
            or not math.isfinite(self.bit_rate_bps)
            or self.bit_rate_bps <= 0
        ):
            raise ReferenceError(f"bit_rate_bps must be > 0, not {self.bit_rate_bps!r}")
        for name, least in (("bits_per_word", 1), ("words_per_axis", 1), ("preload_samples", 0)):
            v = getattr(self, name)
            require_int(name, v, least, error=ReferenceError)

    def sample_time_s(self, n_axes: int) -> float:
        """Wire time of one sample of ``n_axes`` axes (s)."""
        return n_axes * self.words_per_axis * self.bits_per_word / self.bit_rate_bps

    def arrival_s(self, k: int, n_axes: int) -> float:
        """When sample ``k`` has fully arrived, relative to the first strobe (s; <= 0: before)."""
        return (k + 1 - self.preload_samples) * self.sample_time_s(n_axes)


def _check_table(samples: Sequence[Sample]) -> list[Sample]:
    samples = list(samples)
    if not samples:
        raise ReferenceError("reference table must hold at least one sample, not 0")
    n = len(samples[0])
    for k, s in enumerate(samples):
        if len(s) != n:
            raise ReferenceError(f"reference sample {k} has {len(s)} axes, not {n}")
    return samples


class StoredReference:
    """Reference table in DSP memory. ``samples[k]`` is the per-axis tuple for strobe ``k``;
    after the last sample the last one is held. ``words_per_axis`` sets the load cost."""

    def __init__(self, samples: Sequence[Sample], words_per_axis: int = 3) -> None:
        self.samples = _check_table(samples)
        self.n_axes = len(self.samples[0])
        self.words_per_axis = words_per_axis
        self.underruns: list[int] = []

    def take(self, k: int, bus: Bus, strobe_time_s: float) -> Sample:
        """Sample for strobe ``k`` (charging its DSP cost on ``bus``)."""
        bus.compute("load", self.n_axes * self.words_per_axis)
        return self.samples[min(k, len(self.samples) - 1)]


class StreamedReference:
    """Reference streamed by the host over ``link`` (see the module docstring). ``underruns``
    lists the strobe indexes whose sample had not arrived."""

    def __init__(self, samples: Sequence[Sample], link: HostLink | None = None) -> None:
        self.samples = _check_table(samples)
        self.n_axes = len(self.samples[0])
        self.link = link if link is not None else HostLink()
        self.underruns: list[int] = []
        self._last: Sample | None = None
        self._next = 0  # next sample index the FIFO will deliver

    def take(self, k: int, bus: Bus, strobe_time_s: float) -> Sample:
        """Sample for strobe ``k`` at ``strobe_time_s`` after the first strobe, or the previous
        one on an underrun (recorded)."""
        bus.compute("branch")
        i = min(self._next, len(self.samples) - 1)
        if self.link.arrival_s(i, self.n_axes) > strobe_time_s + 1e-15:
            self.underruns.append(k)
            if self._last is not None:
                return self._last
            # nothing ever arrived: the firmware holds the start sample (the host's first word)
            return self.samples[0]
        bus.compute("load", self.n_axes * self.link.words_per_axis)
        self._next += 1
        self._last = self.samples[i]
        return self._last
