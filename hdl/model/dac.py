"""Model of the :class:`~deltaservo.hdl.dac.Ad5754Master` DACs and ServoCore's update requests."""

from __future__ import annotations

from deltaservo.hdl.dac import (
    ADDR_ALL,
    PU_REF_BIT,
    RANGE_BIPOLAR_10V,
    REG_DAC,
    REG_POWER,
    REG_RANGE,
    dac_timing,
    frame_word,
)
from deltaservo.hdl.model.records import NEVER, DacFrame, DacUpdate
from deltaservo.hdl.top import DAC_CHANNELS

__all__ = ["DacModel"]


class DacModel:
    """Every AD5754R of the core (one per 4 axes; none without a DAC output), as frames.

    ServoCore owes DAC j an update after every apply and when the safe state begins, and a
    re-init after TRIGGER.dac_reinit (served first); a registered ``start`` (or ``reinit``) one
    clock after it is owed meets an idle DAC and is served with the codes of its own cycle (0
    while the drive is off). An init (reset, re-init) sends the range and power frames, waits
    the power-up time and is followed, in ``power_up_go``, by a 0 V update. The model does not
    shift bits: it logs each frame with the cycle ``sync_n`` falls (``frames``) and each update
    (``updates``). ``sclk_div`` is the DAC_SCLK_DIV word the bank drives.
    """

    __slots__ = (
        "n_dacs",
        "channels",
        "sclk_div",
        "owed",
        "start",
        "reinit_owed",
        "reinit",
        "idle_from",
        "power_up_go",
        "power_words",
        "timing",
        "updates",
        "frames",
    )

    def __init__(self, n_dacs: int, n_axes: int, sclk_div: int, clk_hz: int, internal_reference: bool = True):
        self.n_dacs = n_dacs
        self.channels = [min(DAC_CHANNELS, n_axes - j * DAC_CHANNELS) for j in range(n_dacs)]
        self.sclk_div = sclk_div
        self.timing = dac_timing(clk_hz)
        self.owed = [0] * n_dacs
        self.start = [0] * n_dacs
        self.reinit_owed = [0] * n_dacs
        self.reinit = [0] * n_dacs
        self.power_words = [
            frame_word(REG_POWER, 0, (1 << n_ch) - 1 | (1 << PU_REF_BIT if internal_reference else 0))
            for n_ch in self.channels
        ]
        self.idle_from: list[float] = [NEVER] * n_dacs  # first cycle a start can be served
        self.power_up_go: list[float] = [NEVER] * n_dacs  # cycle the init's 0 V update is served
        self.updates: list[DacUpdate] = []
        self.frames: list[DacFrame] = []
        for j in range(n_dacs):
            self._init(j, 0)

    def busy(self, now: int) -> bool:
        """STATUS.dac_busy in cycle ``now``: a DAC still shifting (or initialising)."""
        return any(now < idle for idle in self.idle_from)

    def next_event(self, now: int) -> float:
        """The first cycle >= ``now`` in which a step starts or serves something (NEVER: none)."""
        nxt: float = NEVER
        for j, owed in enumerate(self.owed):
            if self.start[j] or self.reinit[j] or self.power_up_go[j] == now:
                return now
            nxt = min(nxt, self.power_up_go[j])
            if owed or self.reinit_owed[j]:
                idle = self.idle_from[j]
                if idle <= now:
                    return now
                nxt = min(nxt, idle)
        return nxt

    def step(self, now: int, off: int, owe: int, active: tuple[int, ...], reinit: int) -> None:
        """The registers of cycle ``now + 1``: ``owe`` (an applied pulse or the rise of ``safe``)
        owes every DAC an update, ``reinit`` (TRIGGER.dac_reinit) a re-init; a start is served
        with ``active`` (0 while the drive is ``off``)."""
        for j in range(self.n_dacs):
            start, re = self.start[j], self.reinit[j]
            if start:
                lo, n_ch = j * DAC_CHANNELS, self.channels[j]
                self._serve(j, now, (0,) * n_ch if off else active[lo : lo + n_ch])
            elif re:
                self._init(j, now)
            elif self.power_up_go[j] == now:
                self.power_up_go[j] = NEVER
                self._serve(j, now, (0,) * self.channels[j])
            self.start[j] = self.reinit[j] = 0
            free = now >= self.idle_from[j] and not start and not re
            if self.reinit_owed[j] and free:
                self.reinit[j], self.reinit_owed[j] = 1, 0
            elif self.owed[j] and free:
                self.start[j], self.owed[j] = 1, 0
            if owe:
                self.owed[j] = 1
            if reinit:
                self.reinit_owed[j] = 1

    def _init(self, j, now):
        frame = self.timing.frame_cycles(self.sclk_div)
        self.frames.append(DacFrame(now + 1, j, frame_word(REG_RANGE, ADDR_ALL, RANGE_BIPOLAR_10V)))
        self.frames.append(DacFrame(now + 1 + frame, j, self.power_words[j]))
        self.power_up_go[j] = now + 2 * frame + self.timing.power_up_cycles
        self.idle_from[j] = NEVER

    def _serve(self, j, now, codes):
        half = self.timing.half_cycles(self.sclk_div)
        frame = self.timing.frame_cycles(self.sclk_div)
        for k, code in enumerate(codes):
            self.frames.append(DacFrame(now + 1 + k * frame, j, frame_word(REG_DAC, k, code)))
        ldac = now + 1 + len(codes) * frame
        self.updates.append(DacUpdate(now, ldac, j, tuple(codes)))
        self.idle_from[j] = ldac + half
