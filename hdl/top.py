"""``ServoCore``: the cores of the servo FPGA behind one Wishbone register bank.

Data flow per sample period (``sync`` clocks; ``t0`` = strobe cycle, phase 0)::

    t0      strobe: every axis' POSITION, EDGE_PERIOD/AGE_CYCLES, ENC_ERRORS, ENC_STATUS,
            INDEX_POSITION and SEQ are latched on the edge ending t0 (one edge for all axes)
    t0+1    snapshot readable on the bus; irq pin high (STATUS.irq_pending)
    ...     firmware reads the snapshot, writes COMMAND_i, writes TRIGGER.irq_ack|commit
    tc      commit pulse (2 clocks after the TRIGGER write request, WRITE_EFFECT_CYCLES) ->
            CommandPath staged set
    ta      apply edge (APPLY_DELAY_CYCLES = d >= 1: edge ending phase d; d = 0: tc + 1);
            ``active`` changes for every axis on that one edge, ``applied`` pulses
    ta+1    DAC: the SPI transfer of all channels starts (Ad5754Master ``start``), LDAC at its
            end updates every channel at once. PWM: compares load at the next counter == 0.

Drive enable (``drive_enable_n``, active low, a flip-flop, 1 through and after reset): the drives
are off until the firmware pulses TRIGGER.arm and a command set is applied after it; any safe state
turns them off again in the same clock, disarms, and zeroes the active command set, so nothing
returns after TRIGGER.clear_faults without a new arm and a fresh applied set. While the drives
are off, the PWM outputs are low and every DAC update sends the 0 V code.

Safe state (``SafetyMonitor.safe``: strobe watchdog, clock watchdog or e-stop): PWM outputs low at
once, drive_enable_n high, and a DAC update with the 0 V code (0x0000) on every channel starts as
soon as the DAC is idle.

The register map is :func:`~deltaservo.hdl.regmap.build_register_map` of the same parameters
(``self.regmap``). Pins (all ``sync``-domain, except the raw encoder, e-stop and SPI inputs, which
the cores synchronise): the host interface, by ``bus``: ``"wishbone"`` a ``bus`` port (Wishbone
slave, see :mod:`~deltaservo.hdl.bank`), ``"spi"`` ``spi_sclk``, ``spi_mosi``, ``spi_cs_n: In(1)``
and ``spi_miso: Out(1)`` (an :class:`~deltaservo.hdl.spi.SpiBridge` in front of the same bank;
frame and maximum SCLK in :mod:`deltaservo.hdl.spi`); then ``enc_a``, ``enc_b``,
``enc_index: In(n_axes)``, ``estop_n: In(1)`` (active low), with a DAC: ``dac_sclk``,
``dac_sdin``, ``dac_sync_n``, ``dac_ldac_n: Out(n_dacs)`` (one AD5754R per 4 axes: channel k of
DAC j is axis 4j + k; only the channels of existing axes are shifted and powered up), with PWM:
``pwm_h``, ``pwm_l``, ``pwm_dir: Out(n_axes)``, then ``drive_enable_n: Out(1)`` (active low), ``irq: Out(1)``.
"""

from __future__ import annotations

from amaranth import Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.bank import RegisterBank, wishbone_signature
from deltaservo.hdl.command import CommandPath
from deltaservo.hdl.dac import Ad5754Master, check_timing, dac_timing
from deltaservo.hdl.formats import COMMAND_BITS
from deltaservo.hdl.pwm import CenterAlignedPwm
from deltaservo.hdl.quadrature import QuadratureDecoder
from deltaservo.hdl.regmap import (
    DEFAULT_CLK_HZ,
    DEFAULT_PWM_FREQUENCY_HZ,
    DEFAULT_SAMPLE_RATE_HZ,
    build_register_map,
)
from deltaservo.hdl.safety import SafetyMonitor
from deltaservo.hdl.spi import SpiBridge
from deltaservo.hdl.timebase import SampleTimebase

__all__ = ["ServoCore", "DAC_CHANNELS", "BUS_KINDS", "DEFAULT_BUS"]

#: channels per AD5754R
DAC_CHANNELS = 4
#: host interfaces the top can be built with
BUS_KINDS = ("wishbone", "spi")
#: the default host interface (and the co-simulation's)
DEFAULT_BUS = "wishbone"


class ServoCore(wiring.Component):
    """Top level: ``n_axes`` (1..8) encoder inputs, command outputs ``output`` ("dac", "pwm",
    "both"), host interface ``bus`` (:data:`BUS_KINDS`). ``clk_hz`` (integer Hz, ≥ 1 MHz) sets
    CLK_HZ and the reset values of SAMPLE_PERIOD_CYCLES (``sample_rate_hz``), PWM_TOP_CYCLES
    (``pwm_frequency_hz``) and DAC_SCLK_DIV (SCLK ≤ 30 MHz). ``dac_internal_reference`` False: an
    external reference on REFIN (the AD5754R's internal one stays powered down);
    ``estop_filter_cycles`` N >= 2: the e-stop pin must read low for N consecutive clocks (off by
    default, see :class:`~deltaservo.hdl.safety.SafetyMonitor`); ``pwm_active_low`` bit i: the PWM
    pair of axis i is active low (off = 1, see :class:`~deltaservo.hdl.pwm.CenterAlignedPwm`);
    ``watchdog_timeout_cycles`` fixes the clock watchdog (default 20 ms of clocks). Bad parameters
    raise ValueError naming the value.

    Latencies: strobe -> snapshot readable and irq high: 1 clock. Bus: one wait state, ack and
    data 2 clocks after the request, a write in its register 2 clocks after it
    (:mod:`deltaservo.hdl.bank`); over SPI the bridge raises those requests at the cycles
    :mod:`deltaservo.hdl.spi` gives. Commit -> ``active``: see
    :class:`~deltaservo.hdl.command.CommandPath`.
    ``applied`` -> DAC ``start``: 2 clocks when the DAC is idle.
    """

    def __init__(
        self,
        n_axes: int = 3,
        clk_hz: int = DEFAULT_CLK_HZ,
        output: str = "both",
        *,
        sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
        pwm_frequency_hz: float = DEFAULT_PWM_FREQUENCY_HZ,
        bus: str = DEFAULT_BUS,
        dac_internal_reference: bool = True,
        estop_filter_cycles: int = 0,
        pwm_active_low: int = 0,
        watchdog_timeout_cycles: int | None = None,
    ):
        try:
            if bus not in BUS_KINDS:
                raise ValueError(f"bus must be one of {', '.join(BUS_KINDS)}, not {bus!r}")
            self.regmap = build_register_map(
                n_axes,
                clk_hz,
                output,
                sample_rate_hz=sample_rate_hz,
                pwm_frequency_hz=pwm_frequency_hz,
                dac_internal_reference=dac_internal_reference,
                watchdog_timeout_cycles=watchdog_timeout_cycles,
            )
            if self.regmap.has_dac:
                check_timing(dac_timing(clk_hz))
        except ValueError:
            self._MustUse__silence = True  # a rejected constructor call is not an unused design
            raise
        if (
            isinstance(estop_filter_cycles, bool)
            or not isinstance(estop_filter_cycles, int)
            or not 0 <= estop_filter_cycles <= 0xFFFF
        ):
            self._MustUse__silence = True
            raise ValueError(
                f"estop_filter_cycles must be an integer in 0..65535, not {estop_filter_cycles!r}"
            )
        if (
            isinstance(pwm_active_low, bool)
            or not isinstance(pwm_active_low, int)
            or not 0 <= pwm_active_low < (1 << n_axes)
        ):
            self._MustUse__silence = True
            raise ValueError(
                f"pwm_active_low must be a bit mask in 0..{(1 << n_axes) - 1}, not {pwm_active_low!r}"
            )
        self.dac_internal_reference = dac_internal_reference
        self.estop_filter_cycles = estop_filter_cycles
        self.pwm_active_low = pwm_active_low
        self.n_axes = n_axes
        self.bus_kind = bus
        self.n_dacs = -(-n_axes // DAC_CHANNELS) if self.regmap.has_dac else 0
        if bus == "spi":
            members = {"spi_sclk": In(1), "spi_mosi": In(1), "spi_cs_n": In(1, init=1), "spi_miso": Out(1)}
        else:
            members = {"bus": In(wishbone_signature(self.regmap.addr_width))}
        members |= {
            "enc_a": In(n_axes),
            "enc_b": In(n_axes),
            "enc_index": In(n_axes),
            "estop_n": In(1, init=1),
        }
        if self.regmap.has_dac:
            members |= {
                "dac_sclk": Out(self.n_dacs),
                "dac_sdin": Out(self.n_dacs),
                "dac_sync_n": Out(self.n_dacs, init=(1 << self.n_dacs) - 1),
                "dac_ldac_n": Out(self.n_dacs, init=(1 << self.n_dacs) - 1),
            }
        if self.regmap.has_pwm:
            members |= {
                "pwm_h": Out(n_axes, init=pwm_active_low),
                "pwm_l": Out(n_axes, init=pwm_active_low),
                "pwm_dir": Out(n_axes),
            }
        members |= {"drive_enable_n": Out(1, init=1), "irq": Out(1)}
        super().__init__(members)

    def _field(self, value, register, name):
        f = self.regmap.definition(register).field(name)
        return value[f.lsb : f.lsb + f.width]

    def elaborate(self, platform):
        m = Module()
        rm, n = self.regmap, self.n_axes
        m.submodules.bank = bank = RegisterBank(rm, lookahead=("APPLY_DELAY_CYCLES", "WATCHDOG_STROBES"))
        if self.bus_kind == "spi":
            m.submodules.spi = bridge = SpiBridge(rm.addr_width)
            wiring.connect(m, bridge.bus, bank.bus)
            m.d.comb += [
                bridge.sclk.eq(self.spi_sclk),
                bridge.mosi.eq(self.spi_mosi),
                bridge.cs_n.eq(self.spi_cs_n),
                self.spi_miso.eq(bridge.miso),
                bridge.bus_error.eq(bank.bus_error.any()),
            ]
        else:
            wiring.connect(m, wiring.flipped(self.bus), bank.bus)
        m.submodules.timebase = tb = SampleTimebase()
        # lookahead: the apply-point compares come from flip-flops (UP5K Fmax), same behaviour
        m.submodules.command = cmd = CommandPath(n, lookahead=True)
        m.submodules.safety = saf = SafetyMonitor(
            lookahead=True,
            watchdog_strobes_init=rm.definition("WATCHDOG_STROBES").reset,
            watchdog_timeout_cycles=rm.definition("WATCHDOG_TIMEOUT_CYCLES").reset,
            estop_filter_cycles=self.estop_filter_cycles,
        )
        decs = []
        for i in range(n):
            dec = QuadratureDecoder()
            m.submodules[f"quadrature{i}"] = dec
            decs.append(dec)

        trig = bank.trigger
        irq_ack = self._field(trig, "TRIGGER", "irq_ack")
        commit = self._field(trig, "TRIGGER", "commit")
        clear_faults = self._field(trig, "TRIGGER", "clear_faults")
        clear_enc = self._field(trig, "TRIGGER", "clear_enc_errors")
        index_arm = self._field(trig, "TRIGGER", "index_arm")
        # the watchdog registers become read-only until reset
        wd_locked = Signal()
        with m.If(self._field(trig, "TRIGGER", "lock_watchdog")):
            m.d.sync += wd_locked.eq(1)
        m.d.comb += bank.lock.eq(wd_locked)

        m.d.comb += [
            tb.period_cycles.eq(bank.sample_period_cycles),
            tb.enable.eq(self._field(bank.control, "CONTROL", "enable")),
            tb.irq_ack.eq(irq_ack),
            self.irq.eq(tb.irq),
        ]

        # The bank's write strobe comes when its copy holds the new word: forward that copy.
        wr_axis = Signal(range(n))
        for i in range(n):
            with m.If(bank.command_wstb[i]):
                m.d.comb += wr_axis.eq(i)
        m.d.comb += [
            cmd.wr_en.eq(bank.command_wstb.any()),
            cmd.wr_axis.eq(wr_axis),
            cmd.wr_data.eq(bank.command.as_value().word_select(wr_axis, COMMAND_BITS)),
            cmd.commit.eq(commit),
            cmd.zero.eq(saf.safe),
            cmd.seq.eq(tb.seq),
            cmd.phase_cycles.eq(tb.phase_cycles),
            cmd.apply_delay_cycles.eq(bank.apply_delay_cycles),
            cmd.phase_zero.eq(tb.phase_zero),
            cmd.phase_plus_one_cycles.eq(tb.phase_plus_one_cycles),
            cmd.apply_delay_next.eq(bank.apply_delay_cycles_next),
        ]

        m.d.comb += [
            saf.strobe.eq(tb.strobe),
            saf.applied.eq(cmd.applied),
            saf.seq.eq(tb.seq),
            saf.watchdog_strobes.eq(bank.watchdog_strobes),
            saf.watchdog_strobes_next.eq(bank.watchdog_strobes_next),
            saf.estop_n.eq(self.estop_n),
            saf.clear.eq(clear_faults),
            saf.arm.eq(self._field(trig, "TRIGGER", "arm")),
            self.drive_enable_n.eq(saf.drive_enable_n),
        ]

        # Snapshot: every axis on the edge that ends the strobe cycle.
        seq_snap = Signal(32)
        with m.If(tb.strobe):
            m.d.sync += seq_snap.eq(tb.seq + 1)  # the strobe's own number (seq increments on it)
        m.d.comb += bank.seq.eq(seq_snap)
        for i, dec in enumerate(decs):
            m.d.comb += [
                dec.a.eq(self.enc_a[i]),
                dec.b.eq(self.enc_b[i]),
                dec.index.eq(self.enc_index[i]),
                dec.filter_cycles.eq(bank.filter_cycles[i]),
                dec.index_arm.eq(index_arm[i]),
                dec.clear.eq(clear_enc),
            ]
            snaps = {
                "position": dec.position,
                "edge_period_cycles": dec.edge_period_cycles,
                "edge_age_cycles": dec.edge_age_cycles,
                "index_position": dec.index_position,
            }
            errors = self._pack(
                m, "ENC_ERRORS", f"_{i}", illegal_count=dec.illegal_count, glitch_count=dec.glitch_count
            )
            status = self._pack(
                m,
                "ENC_STATUS",
                f"_{i}",
                illegal_flag=dec.illegal_flag,
                glitch_flag=dec.glitch_flag,
                index_armed=dec.index_armed,
                index_latched=dec.index_latched,
                direction=dec.direction,
            )
            snaps |= {"enc_errors": errors, "enc_status": status}
            for port, value in snaps.items():
                reg = Signal(len(value), name=f"snap_{port}_{i}")
                with m.If(tb.strobe):
                    m.d.sync += reg.eq(value)
                m.d.comb += getattr(bank, port)[i].eq(reg)

        bus_error = bank.bus_error.any()
        dac_busy = Signal()
        m.d.comb += [
            bank.applied_seq.eq(cmd.applied_seq),
            bank.fault_seq.eq(saf.fault_seq),
            bank.late_commit_count.eq(cmd.late_commit_count),
            bank.irq_overrun_count.eq(tb.irq_overrun_count),
            bank.status.eq(
                self._pack(
                    m,
                    "STATUS",
                    irq_pending=tb.irq,
                    safe=saf.safe,
                    drive_enable=~saf.drive_enable_n,
                    fault_watchdog=saf.fault_watchdog,
                    fault_estop=saf.fault_estop,
                    commit_pending=cmd.commit_pending,
                    bus_error=bus_error,
                    dac_busy=dac_busy,
                    armed=saf.armed,
                    watchdog_locked=wd_locked,
                )
            ),
        ]

        if rm.has_dac:
            self._elaborate_dac(m, bank, cmd, saf, dac_busy)
        if rm.has_pwm:
            m.submodules.pwm = pwm = CenterAlignedPwm(n_channels=n, active_low=self.pwm_active_low)
            m.d.comb += [
                pwm.top_cycles.eq(bank.pwm_top_cycles),
                pwm.duty.eq(cmd.active),
                pwm.mode.eq(self._field(bank.pwm_config, "PWM_CONFIG", "mode")),
                pwm.deadtime_cycles.eq(self._field(bank.pwm_config, "PWM_CONFIG", "deadtime_cycles")),
                pwm.safe.eq(saf.drive_enable_n),  # rises with safe
                self.pwm_h.eq(pwm.pwm_h),
                self.pwm_l.eq(pwm.pwm_l),
                self.pwm_dir.eq(pwm.dir),
            ]
        return m

    def _elaborate_dac(self, m, bank, cmd, saf, dac_busy):
        # An update is owed after every apply and when the safe state begins; it starts as soon
        # as the DAC is idle, so none is lost to a transfer (or the init sequence) in progress.
        # A re-init (TRIGGER.dac_reinit) is owed the same way and served first.
        safe_d = Signal()
        m.d.sync += safe_d.eq(saf.safe)
        reinit_pulse = self._field(bank.trigger, "TRIGGER", "dac_reinit")
        busy = []
        for j in range(self.n_dacs):
            n_ch = min(DAC_CHANNELS, self.n_axes - j * DAC_CHANNELS)
            dac = Ad5754Master(
                n_channels=n_ch, clk_hz=self.regmap.clk_hz, internal_reference=self.dac_internal_reference
            )
            m.submodules[f"dac{j}"] = dac
            owed = Signal(name=f"dac{j}_owed")
            reinit_owed = Signal(name=f"dac{j}_reinit_owed")
            # registered start keeps the DAC's own control logic off the path from busy to start;
            # an idle DAC stays idle until started, so busy sampled one clock earlier is exact
            start = Signal(name=f"dac{j}_start")
            reinit = Signal(name=f"dac{j}_reinit")
            m.d.sync += [start.eq(0), reinit.eq(0)]
            free = ~dac.busy & ~start & ~reinit
            with m.If(reinit_owed & free):
                m.d.sync += [reinit.eq(1), reinit_owed.eq(0)]
            with m.Elif(owed & free):
                m.d.sync += [start.eq(1), owed.eq(0)]
            with m.If(cmd.applied | (saf.safe & ~safe_d)):
                m.d.sync += owed.eq(1)
            with m.If(reinit_pulse):
                m.d.sync += reinit_owed.eq(1)
            for k in range(n_ch):  # channel k of DAC j is axis 4j + k
                axis = j * DAC_CHANNELS + k
                m.d.comb += dac.codes[k].eq(Mux(saf.drive_enable_n, 0, cmd.active[axis]))
            m.d.comb += [
                dac.start.eq(start),
                dac.reinit.eq(reinit),
                dac.sclk_div.eq(bank.dac_sclk_div),
                self.dac_sclk[j].eq(dac.sclk),
                self.dac_sdin[j].eq(dac.sdin),
                self.dac_sync_n[j].eq(dac.sync_n),
                self.dac_ldac_n[j].eq(dac.ldac_n),
            ]
            busy.append(dac.busy)
        any_busy = busy[0]
        for b in busy[1:]:
            any_busy = any_busy | b
        m.d.comb += dac_busy.eq(any_busy)

    def _pack(self, m, register, suffix="", **values):
        """A register word assembled from named field values (unnamed bits 0)."""
        reg = self.regmap.definition(register)
        word = Signal(reg.width, name=f"{register.lower()}_word{suffix}")
        for name, value in values.items():
            f = reg.field(name)
            m.d.comb += word[f.lsb : f.lsb + f.width].eq(value)
        return word
