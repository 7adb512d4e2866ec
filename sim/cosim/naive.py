"""The benchmark's naive co-simulation: the same closed loop with the clock and the encoder edges
in Python (the reference of the speed goal "≥ 20× a naive cocotb set-up", ``bench/bench_cosim.py``).

It runs on a ``BuildConfig(naive=True)`` testbench (:func:`~deltaservo.sim.cosim.tb_top.render_tb_top`:
``clk``, ``enc_a_in`` and ``enc_b_in`` are inputs, no HDL encoder emulator) with the same core,
plant, firmware model and time base as :func:`~deltaservo.sim.cosim.closed_loop.closed_loop`,
which it reuses (:func:`~deltaservo.sim.cosim.closed_loop.run_job`) with :class:`NaiveTestbench`:

* the clock is ``cocotb.clock.Clock(dut.clk, period, impl="py")`` started low, so its edges fall
  where the HDL clock's do (posedge k at ``(2k + 1)·half``): a Python wake per clock edge;
* each encoder window is walked by a Python task that wakes once per x4 edge, in the middle of
  the edge's cycle, and writes the new A/B levels; the core samples them at the edge that ends
  that cycle, as it samples the emulator's (which changes them at the edge that starts it).

So the latched counts must equal the fast set-up's (the benchmark asserts it). Fault injection
is not available here.
"""

from __future__ import annotations

from deltaservo.sim.cosim.closed_loop import run_job
from deltaservo.sim.cosim.tb import Testbench
from deltaservo.sim.cosim.tb_top import half_period_ps, quadrature_pins

__all__ = ["NaiveTestbench", "naive_job"]


class NaiveTestbench(Testbench):
    """:class:`~deltaservo.sim.cosim.tb.Testbench` for a naive build: Python clock, encoder pins
    written from Python at every edge (``wakes`` counts the edge wakes too, not the clock's)."""

    def _init_encoders(self) -> None:
        # no HDL emulator in this build: the pins are driven from Python
        self._count = [0] * self.n_axes
        self._phase = [0] * self.n_axes
        self._window_id = [0] * self.n_axes
        self._a = self._b = 0
        self._clock = None

    def _drive_pins(self, axis: int) -> None:
        a, b = quadrature_pins(self._count[axis] + self._phase[axis])
        bit = 1 << axis
        self._a = (self._a | bit) if a else (self._a & ~bit)
        self._b = (self._b | bit) if b else (self._b & ~bit)
        self.dut.enc_a_in.value = self._a
        self.dut.enc_b_in.value = self._b

    async def start(self, resting_counts=None) -> int:
        from cocotb.clock import Clock

        d = self.dut
        for name in ("bus_adr", "bus_dat_w", "bus_cyc", "bus_stb", "bus_we", "enc_index_in"):
            getattr(d, name).value = 0
        d.bus_sel.value = 0xF
        d.estop_n.value = 1
        for i in range(self.n_axes):
            self._phase[i] = (resting_counts[i] & 3) if resting_counts else 0
            self._drive_pins(i)
        self._clock = Clock(d.clk, 2 * half_period_ps(self.clk_hz), unit="ps", impl="py")
        self._clock.start(start_high=False)
        await self.wait_cycle(0)
        return 0

    async def _walk(self, axis: int, window, window_id: int) -> None:
        step = 1 if window.target > self._count[axis] else -1
        at = window.first_cycle
        while self._count[axis] != window.target:
            await self.wait_cycle(at)
            if self._window_id[axis] != window_id:  # a newer window took over (as in the emulator)
                return
            self._count[axis] += step
            self._drive_pins(axis)
            at += window.spacing_cycles

    def load_encoders(self, windows) -> None:
        import cocotb

        for i, w in enumerate(windows):
            if w is None:
                continue
            self._window_id[i] += 1
            cocotb.start_soon(self._walk(i, w, self._window_id[i]))

    def encoder_count(self, axis: int) -> int:
        return self._count[axis]

    def inject(self, *args, **kwargs) -> None:
        raise NotImplementedError("the naive testbench has no fault injector")


try:
    import cocotb as _cocotb
except ImportError:  # pragma: no cover - cocotb is a dependency
    _cocotb = None

if _cocotb is not None:

    @_cocotb.test()
    async def naive_job(dut):
        """The cocotb test body: the closed loop of the job on the naive testbench."""
        await run_job(dut, NaiveTestbench, faults=False)
