"""The voltage a PWM-only build drives into the plant: the H-bridge's mean over each plant step.

A build without the DAC (``build.output = "pwm"``) drives each joint's bridge with
sign-magnitude PWM (PWM_CONFIG.mode 0, the reset value): ``pwm_h`` the pulse, ``dir`` the sign.
The plant integrates over ``[t_n, t_n+1)`` the mean bridge voltage of the step before,

    u_n = (acc(t_n) - acc(t_n-1)) / cycles_per_plant_step · COMMAND_FULL_SCALE_V,

where ``acc(c)`` is the signed count of pin cycles before ``c`` with ``pwm_h`` high (+1 with
``dir`` low, -1 with it high): what the co-simulation's testbench counts in ``pwm_acc_i``
(``sim/cosim/tb_top.py``) and :class:`PwmAccumulator` computes from the FPGA model's compare
loads. So the PWM path adds one plant step (100 µs by default) of averaging delay on top of the
PWM's own ``top + 2 .. 3·top + 2`` clocks (``hdl/pwm.py``). u_0 is 0 V (no step before it; the
duties are 0 until the first interrupt's command anyway). Not modelled: the outputs held low while
the safe state is on and until the next period after it ends (the plant gets 0 V while
``drive_enable`` is low in any case), and mode 1 (complementary pair with dead time).
"""

from __future__ import annotations

from collections.abc import Sequence

from deltaservo.hdl.formats import COMMAND_FULL_SCALE_V

__all__ = ["PwmAccumulator", "PwmVoltage", "high_cycles_before"]


def _high_in(t: int, start: int, top: int, compare: int) -> int:
    """Clock iterations in ``[start, t)`` whose pin (shown one cycle later) is high, for a
    period grid starting at ``start``: high where ``j = (t - start) mod 2·top`` lies in
    ``[top - compare, top + compare - 1]`` (the counter ``<= compare``, hdl/pwm.py)."""
    if t <= start or compare <= 0:
        return 0
    full, rem = divmod(t - start, 2 * top)
    return full * 2 * compare + min(max(rem - (top - compare), 0), 2 * compare)


class PwmAccumulator:
    """``acc(c)`` per axis from the FPGA model's :attr:`~deltaservo.hdl.model.ServoCoreModel.pwm_loads`
    (a growing list of :class:`~deltaservo.hdl.model.records.PwmLoad`; the reset set, off, is
    implied at cycle 0). Calls must not go back in time; each integrates only what is new."""

    def __init__(self, loads: Sequence, n_axes: int):
        self.loads = loads
        self.n_axes = n_axes
        self._t = 0  # clock iterations [0, _t) are counted
        self._acc = [0] * n_axes
        self._i = -1  # index of the load in force at _t (-1: the reset set)

    def _segment(self, i: int):
        if i < 0:
            return 0, 1, True, (0,) * self.n_axes, (0,) * self.n_axes
        ld = self.loads[i]
        return ld.cycle, ld.top_cycles, ld.off, ld.compares, ld.signs

    def __call__(self, cycle: int) -> list[int]:
        """Signed high pin cycles before ``cycle`` per axis (pin cycle p shows iteration p - 1)."""
        end = max(cycle - 1, 0)
        if end < self._t:
            raise ValueError(f"PwmAccumulator asked for cycle {cycle} after {self._t + 1}")
        while self._t < end:
            nxt = self._i + 1
            seg_end = self.loads[nxt].cycle if nxt < len(self.loads) else None
            stop = end if seg_end is None else min(end, seg_end)
            start, top, off, compares, signs = self._segment(self._i)
            if not off:
                for a in range(self.n_axes):
                    n = _high_in(stop, start, top, compares[a]) - _high_in(self._t, start, top, compares[a])
                    self._acc[a] += -n if signs[a] else n
            self._t = stop
            if seg_end is not None and stop == seg_end:
                self._i = nxt
        return list(self._acc)


def high_cycles_before(pins: Sequence[tuple[int, int, int, int]], cycle: int, axis: int) -> int:
    """The same count from ``(cycle, pwm_h, pwm_l, dir)`` pin words (``ServoCoreModel.pwm_pins``):
    the oracle of the tests."""
    total = 0
    for (c0, h, _, d), nxt in zip(pins, [*pins[1:], (cycle, 0, 0, 0)]):
        c1 = min(nxt[0], cycle)
        if c1 > c0 and (h >> axis) & 1:
            total += -(c1 - c0) if (d >> axis) & 1 else c1 - c0
    return total


class PwmVoltage:
    """Per boundary the plant voltages of a PWM-only build from ``acc(t_n)`` readings."""

    def __init__(self, cycles_per_plant_step: int):
        self.cycles = cycles_per_plant_step
        self._last: list[int] | None = None

    def volts(self, acc: Sequence[int], enabled: int) -> list[float]:
        """The voltages for the step starting at the boundary where ``acc`` was read."""
        last, self._last = self._last, list(acc)
        if last is None or not enabled:
            return [0.0] * len(acc)
        return [(a - b) / self.cycles * COMMAND_FULL_SCALE_V for a, b in zip(acc, last)]
