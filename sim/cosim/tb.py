"""The cocotb side of the testbench: time base, encoder emulators, DAC and PWM monitors, e-stop.

:class:`Testbench` wraps the ``cosim_tb`` handle (see :mod:`deltaservo.sim.cosim.tb_top`). Time
is counted in FPGA cycles, 0 = the first cycle after reset (the numbering of
:mod:`deltaservo.firmware_model.timebase`); :meth:`Testbench.wait_cycle` wakes Python in the
middle (at the falling clock edge) of a given cycle, where it may read what the core shows in that
cycle and set the inputs the core samples at the edge that ends it. Python never waits on clock
edges itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from deltaservo.hdl.formats import dac_code_to_command
from deltaservo.hdl.top import DAC_CHANNELS
from deltaservo.sim.cosim.tb_top import RESET_CYCLES, half_period_ps

__all__ = ["Testbench", "EncoderWindow", "TimeBaseError"]


class TimeBaseError(RuntimeError):
    """Python was asked to act in a cycle that has already passed."""


@dataclass(frozen=True)
class EncoderWindow:
    """One window of the encoder emulator: walk to ``target`` (x4 count), first edge at cycle
    ``first_cycle`` (pins hold the new level from that cycle), then one edge every
    ``spacing_cycles`` (>= 1) until the target is reached."""

    target: int
    first_cycle: int
    spacing_cycles: int


class Testbench:
    """Access to one running ``cosim_tb`` (``dut``) of a core with ``n_axes`` axes at ``clk_hz``."""

    def __init__(self, dut, n_axes: int, clk_hz: int, has_dac: bool, has_pwm: bool):
        from cocotb.utils import get_sim_steps

        self.dut = dut
        self.n_axes = n_axes
        self.clk_hz = clk_hz
        self.has_dac = has_dac
        self.has_pwm = has_pwm
        self.period_steps = get_sim_steps(2 * half_period_ps(clk_hz), "ps")
        self._wakes = 0
        self._init_encoders()
        if has_dac:
            self._n_dacs = -(-n_axes // DAC_CHANNELS)
            self._dac_code = dut.dac_code
            self._dac_ok = (dut.dac_powered, dut.dac_range_ok)
        if has_pwm:
            self._pwm_acc = [getattr(dut, f"pwm_acc_{i}") for i in range(n_axes)]

    def _init_encoders(self) -> None:
        """Handles of the HDL encoder emulators (a build without them overrides this)."""
        self._enc_load = 0
        self._inj_load = 0
        self._enc = [
            (
                getattr(self.dut, f"enc_target_{i}"),
                getattr(self.dut, f"enc_first_{i}"),
                getattr(self.dut, f"enc_spacing_{i}"),
            )
            for i in range(self.n_axes)
        ]

    # --- time base --------------------------------------------------------------------------
    @property
    def wakes(self) -> int:
        """Number of times :meth:`wait_cycle` suspended Python (a cost figure)."""
        return self._wakes

    def cycle(self) -> int:
        """The current cycle (valid while Python runs at a falling edge)."""
        from cocotb.utils import get_sim_time

        return get_sim_time("step") // self.period_steps - RESET_CYCLES

    async def wait_cycle(self, cycle: int) -> None:
        """Suspend until the middle of ``cycle``; a cycle already running is not waited for,
        one that has passed raises :class:`TimeBaseError`."""
        from cocotb.triggers import Timer
        from cocotb.utils import get_sim_time

        target = (cycle + RESET_CYCLES) * self.period_steps
        now = get_sim_time("step")
        if target > now:
            self._wakes += 1
            await Timer(target - now, "step")
        elif now - target >= self.period_steps:
            raise TimeBaseError(f"cycle {cycle} has passed (now in cycle {self.cycle()})")

    async def start(self, resting_counts=None) -> int:
        """Initialise every input (the encoder pins at the quadrature state of
        ``resting_counts``, default 0 per axis) and wait for cycle 0, the first after reset."""
        d = self.dut
        for name in (
            "bus_adr",
            "bus_dat_w",
            "bus_cyc",
            "bus_stb",
            "bus_we",
            "enc_load",
            "inj_load",
            "enc_index_in",
        ):
            getattr(d, name).value = 0
        d.bus_sel.value = 0xF
        d.estop_n.value = 1
        for i in range(self.n_axes):
            for sig in self._enc[i]:
                sig.value = 0
            for name in ("inj_first", "inj_len", "inj_period", "inj_count", "inj_mask"):
                getattr(d, f"{name}_{i}").value = 0
            getattr(d, f"enc_phase_{i}").value = (resting_counts[i] & 3) if resting_counts else 0
        await self.wait_cycle(0)
        return 0

    # --- encoder emulators --------------------------------------------------------------------
    def load_encoders(self, windows) -> None:
        """Start one :class:`EncoderWindow` per axis (``None`` leaves an axis as it is). Call at
        the middle of a cycle before each window's ``first_cycle``."""
        mask = 0
        for i, w in enumerate(windows):
            if w is None:
                continue
            tgt, first, sp = self._enc[i]
            tgt.value = w.target & 0xFFFFFFFF
            first.value = w.first_cycle
            sp.value = w.spacing_cycles
            mask |= 1 << i
        if mask:
            self._enc_load ^= mask
            self.dut.enc_load.value = self._enc_load

    def encoder_count(self, axis: int) -> int:
        """The emulator's present count of ``axis`` (signed 32 bits)."""
        return getattr(self.dut, f"enc_cur_{axis}").value.to_signed()

    def inject(
        self,
        axis: int,
        first_cycle: int,
        length_cycles: int,
        mask: int,
        count: int = 1,
        period_cycles: int = 0,
    ) -> None:
        """XOR ``mask`` (bit 0 = A, bit 1 = B) onto the encoder pins of ``axis`` for
        ``length_cycles`` cycles from ``first_cycle``, ``count`` times every ``period_cycles``."""
        d = self.dut
        getattr(d, f"inj_first_{axis}").value = first_cycle
        getattr(d, f"inj_len_{axis}").value = length_cycles
        getattr(d, f"inj_period_{axis}").value = period_cycles
        getattr(d, f"inj_count_{axis}").value = count
        getattr(d, f"inj_mask_{axis}").value = mask
        self._inj_load ^= 1 << axis
        d.inj_load.value = self._inj_load

    def set_estop(self, pressed: bool) -> None:
        self.dut.estop_n.value = 0 if pressed else 1

    # --- outputs --------------------------------------------------------------------------------
    def drive_enable(self) -> int:
        return int(self.dut.drive_enable.value)

    def irq(self) -> int:
        return int(self.dut.irq.value)

    def dac_commands(self) -> list[int]:
        """Each channel's DAC register as a signed SQ1.15 command word (what its output shows);
        an unpowered channel or one without the ±10 V range selected reads ``None``."""
        word = int(self._dac_code.value)
        powered, range_ok = (int(s.value) for s in self._dac_ok)
        out = []
        for ch in range(self.n_axes):
            ok = (powered >> ch) & (range_ok >> ch) & 1
            out.append(dac_code_to_command((word >> (16 * ch)) & 0xFFFF) if ok else None)
        return out

    def dac_stats(self, dac: int = 0) -> dict:
        """LDAC count, last LDAC cycle, frames and bad frames of DAC ``dac``."""
        d = self.dut
        return {
            name: int(getattr(d, f"dac_{name}_{dac}").value)
            for name in ("ldac_count", "ldac_cycle", "frames", "bad_frames")
        }

    def pwm_accumulators(self) -> list[int]:
        """Per channel: signed sum of the cycles ``pwm_h`` was high (+1 with DIR 0, -1 with DIR 1)."""
        return [s.value.to_signed() for s in self._pwm_acc]
