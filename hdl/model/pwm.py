"""Model of :class:`~deltaservo.hdl.pwm.CenterAlignedPwm`, advanced lazily to each input change."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from deltaservo.hdl.formats import COMMAND_FRAC_BITS
from deltaservo.hdl.model.command import CommandPathModel
from deltaservo.hdl.model.records import PwmLoad
from deltaservo.hdl.pwm import MUL_CYCLES_PER_CHANNEL
from deltaservo.hdl.regmap import Field

#: what a counter turn sampled: (cycle the compares are ready, top, off, compares, signs)
_Sampled = tuple[int, int, bool, tuple[int, ...], tuple[int, ...]]

__all__ = ["PwmModel"]


class PwmModel:
    """The compare sets the PWM loads at its period boundaries, as :class:`PwmLoad` records.

    Its inputs are ``top_cycles_in`` (the PWM_TOP_CYCLES word), the duty ``command.active`` and
    the PWM_CONFIG words in ``config_changes`` (``(cycle, word)``); :meth:`advance` must be
    called up to the cycle of any change of the first two before it happens. A counter turn
    (``next_turn_cycle``) samples top and duties; the multiplier's compares load at the boundary
    that ends the period once they are ready. ``loads`` holds the loads that change something.
    """

    __slots__ = (
        "enabled",
        "n_axes",
        "command",
        "top_cycles_in",
        "config_changes",
        "config_fields",
        "next_turn_cycle",
        "top_cycles",
        "off",
        "compares",
        "signs",
        "multiplying",
        "multiply_cycles",
        "loads",
        "active_low",
    )

    def __init__(
        self,
        enabled: bool,
        n_axes: int,
        command: CommandPathModel,
        top_cycles: int,
        config: int,
        config_fields: Mapping[str, Field],
        active_low: int = 0,
    ):
        self.enabled = enabled
        self.active_low = active_low  # bit i: pair i's pins are inverted (off = 1)
        self.n_axes = n_axes
        self.command = command
        self.top_cycles_in = top_cycles
        self.config_changes = [(0, config)]
        self.config_fields = config_fields  # PWM_CONFIG field name -> regmap Field
        self.next_turn_cycle = 0
        # the set loaded now
        self.top_cycles, self.off = 1, True
        self.compares, self.signs = (0,) * n_axes, (0,) * n_axes
        self.multiplying: _Sampled | None = None  # the set the multiplier works on
        self.multiply_cycles = MUL_CYCLES_PER_CHANNEL * n_axes + 1
        self.loads: list[PwmLoad] = []

    def advance(self, limit: int) -> None:
        """Process every counter turn (duty and top sampling) in cycles < ``limit``."""
        if not self.enabled:
            return
        turn = self.next_turn_cycle
        while turn < limit:
            pending = self.multiplying
            if pending is None:
                top_in = self.top_cycles_in
                top = top_in or 1
                off = top_in == 0
                duty = self.command.active
                compares = tuple(abs(v) * top >> COMMAND_FRAC_BITS for v in duty)
                signs = tuple(int(v < 0) for v in duty)
                ready = turn + self.multiply_cycles
                if (
                    top == self.top_cycles
                    and ready <= turn + top
                    and off == self.off
                    and compares == self.compares
                    and signs == self.signs
                ):
                    # steady: every period until limit samples and loads the same set
                    k = -(-(limit - turn) // (2 * top))
                    turn += 2 * top * k
                    continue
                pending = self.multiplying = (ready, top, off, compares, signs)
            boundary = turn + self.top_cycles  # the last cycle of this period
            if pending[0] <= boundary:
                self.multiplying = None
                _, top, off, compares, signs = pending
                if (top, off, compares, signs) != (self.top_cycles, self.off, self.compares, self.signs):
                    self.loads.append(PwmLoad(boundary + 1, top, off, compares, signs))
                self.top_cycles, self.off, self.compares, self.signs = top, off, compares, signs
            turn = boundary + self.top_cycles
        self.next_turn_cycle = turn

    def pins(
        self, end: int, drive_enable_changes: Sequence[tuple[int, int]]
    ) -> list[tuple[int, int, int, int]]:
        """``(cycle, pwm_h, pwm_l, dir)`` pin words (bit i = axis i) at every change before
        ``end``, rebuilt clock by clock from the loads, the safe state and PWM_CONFIG (slow;
        :meth:`advance` to ``end`` first)."""
        n = self.n_axes
        loads = [PwmLoad(0, 1, True, (0,) * n, (0,) * n)] + [ld for ld in self.loads if ld.cycle < end]
        safe_changes = [(c, 1 - v) for c, v in drive_enable_changes]
        configs = self.config_changes
        mode_field, dead_field = self.config_fields["mode"], self.config_fields["deadtime_cycles"]
        inv = self.active_low
        out = [(0, inv, inv, 0)]
        h_before = [0] * n
        dead_left = [0] * n
        blocked = 1
        li = si = ci = 0
        load = loads[0]
        period_start = 0
        safe = 0
        config = configs[0][1]
        pins = (inv, inv, 0)
        for t in range(end - 1):
            if li + 1 < len(loads) and loads[li + 1].cycle == t:
                li += 1
                load, period_start = loads[li], t
            while si < len(safe_changes) and safe_changes[si][0] <= t:
                safe = safe_changes[si][1]
                si += 1
            while ci < len(configs) and configs[ci][0] <= t:
                config = configs[ci][1]
                ci += 1
            top = load.top_cycles
            j = (t - period_start) % (2 * top)
            r = top - j if j < top else j - top + 1
            boundary = j == 2 * top - 1
            mode = (config & mode_field.mask) >> mode_field.lsb
            dead = (config & dead_field.mask) >> dead_field.lsb
            gate = not (safe or blocked or load.off)
            hw = lw = dw = 0
            for i in range(n):
                h = r <= load.compares[i]
                dead_next = dead if h != h_before[i] else max(dead_left[i] - 1, 0)
                h_before[i], dead_left[i] = h, dead_next
                quiet = dead_next == 0
                if mode:
                    hw |= (gate and h and quiet) << i
                    lw |= (gate and not h and quiet) << i
                else:
                    hw |= (gate and h) << i
                dw |= (gate and load.signs[i]) << i
            if safe:
                blocked = 1
            elif boundary:
                blocked = 0
            hw, lw = hw ^ inv, lw ^ inv
            if (hw, lw, dw) != pins:
                pins = (hw, lw, dw)
                out.append((t + 1, hw, lw, dw))
        return out
