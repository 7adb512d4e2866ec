"""Model of :class:`~deltaservo.hdl.top.ServoCore`: the inputs, and the scheduler of the cores.

The scheduler keeps one clock, :attr:`ServoCoreModel.now`: the cycle the model's registers are
in, and the earliest cycle an input may name. It steps the cores clock by clock only in cycles
in which something happens (a strobe, a bus access taking effect, an apply edge, a DAC start,
a safety change, an e-stop edge) and jumps over the rest; the decoders and the PWM are lazy and
catch up when their state is needed.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from deltaservo.hdl.command import APPLY_DELAY_LATENCY_CYCLES
from deltaservo.hdl.model.bank import RegisterBankModel
from deltaservo.hdl.model.command import CommandPathModel
from deltaservo.hdl.model.dac import DacModel
from deltaservo.hdl.model.pwm import PwmModel
from deltaservo.hdl.model.quadrature import QuadratureDecoderModel
from deltaservo.hdl.model.records import U32_MASK, ModelInputError, check_cycle
from deltaservo.hdl.model.safety import SafetyMonitorModel
from deltaservo.hdl.model.timebase import TimebaseModel
from deltaservo.hdl.quadrature import FILTER_COPY_CYCLES
from deltaservo.hdl.regmap import (
    BUS_ACCESS_CYCLES,
    DEFAULT_CLK_HZ,
    DEFAULT_PWM_FREQUENCY_HZ,
    DEFAULT_SAMPLE_RATE_HZ,
    WRITE_EFFECT_CYCLES,
    build_register_map,
)
from deltaservo.hdl.safety import WATCHDOG_STROBES_LATENCY_CYCLES
from deltaservo.hdl.top import DAC_CHANNELS

__all__ = ["ServoCoreModel"]

#: ENC_ERRORS and ENC_STATUS fields, in the order of the decoder outputs they pack
_ENC_FIELDS = (
    ("ENC_ERRORS", "illegal_count"),
    ("ENC_ERRORS", "glitch_count"),
    ("ENC_STATUS", "illegal_flag"),
    ("ENC_STATUS", "glitch_flag"),
    ("ENC_STATUS", "index_armed"),
    ("ENC_STATUS", "index_latched"),
    ("ENC_STATUS", "direction"),
)


class ServoCoreModel:
    """Event-driven bit-true model of ``ServoCore(n_axes, clk_hz, output, ...)``.

    Same parameters as :class:`~deltaservo.hdl.top.ServoCore` (bad values raise the same
    ``ValueError``). See :mod:`deltaservo.hdl.model` for the time convention, inputs and outputs.
    The cores' models are attributes: ``bank``, ``timebase``, ``command``, ``safety``, ``dac``,
    ``pwm`` and ``decoders`` (one per axis).
    """

    def __init__(
        self,
        n_axes: int = 3,
        clk_hz: int = DEFAULT_CLK_HZ,
        output: str = "both",
        *,
        sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
        pwm_frequency_hz: float = DEFAULT_PWM_FREQUENCY_HZ,
        dac_internal_reference: bool = True,
        estop_filter_cycles: int = 0,
        pwm_active_low: int = 0,
        watchdog_timeout_cycles: int | None = None,
    ):
        rm = build_register_map(
            n_axes,
            clk_hz,
            output,
            sample_rate_hz=sample_rate_hz,
            pwm_frequency_hz=pwm_frequency_hz,
            dac_internal_reference=dac_internal_reference,
            watchdog_timeout_cycles=watchdog_timeout_cycles,
        )
        self.regmap = rm
        self.n_axes = n_axes

        def reset(name):
            return rm.definition(name).reset if name in rm else 0

        trigger = rm.definition("TRIGGER")
        self._irq_ack = trigger.field("irq_ack").mask
        self._commit = trigger.field("commit").mask
        self._clear_faults = trigger.field("clear_faults").mask
        self._clear_enc_errors = trigger.field("clear_enc_errors").mask
        self._arm = trigger.field("arm").mask
        self._lock = trigger.field("lock_watchdog").mask
        self._dac_reinit = trigger.field("dac_reinit").mask if rm.has_dac else 0
        self._index_arm_lsb = trigger.field("index_arm").lsb
        self._enable_mask = rm.definition("CONTROL").field("enable").mask
        self._status_lsb = {f.name: f.lsb for f in rm.definition("STATUS").fields}
        self._enc_lsb = tuple(rm.definition(reg).field(name).lsb for reg, name in _ENC_FIELDS)

        self.now = 0
        enable = reset("CONTROL") & self._enable_mask
        self.timebase = tb = TimebaseModel(enable, reset("SAMPLE_PERIOD_CYCLES"))
        self.command = cmd = CommandPathModel(n_axes, reset("APPLY_DELAY_CYCLES"), before_apply=None)
        self.safety = saf = SafetyMonitorModel(
            reset("WATCHDOG_STROBES"), reset("WATCHDOG_TIMEOUT_CYCLES"), estop_filter_cycles
        )
        self.decoders = [QuadratureDecoderModel(reset("FILTER_CYCLES")) for _ in range(n_axes)]
        self.n_dacs = -(-n_axes // DAC_CHANNELS) if rm.has_dac else 0
        self.dac = DacModel(self.n_dacs, n_axes, reset("DAC_SCLK_DIV"), clk_hz, dac_internal_reference)
        config_fields = {f.name: f for f in rm.definition("PWM_CONFIG").fields} if rm.has_pwm else {}
        self.pwm = PwmModel(
            rm.has_pwm,
            n_axes,
            cmd,
            reset("PWM_TOP_CYCLES"),
            reset("PWM_CONFIG"),
            config_fields,
            pwm_active_low,
        )
        cmd.before_apply = self.pwm.advance  # the PWM samples the outgoing set up to the apply
        self.seq_snapshot = 0  # ServoCore's SEQ register, latched on the strobe
        self.bank = RegisterBankModel(
            rm,
            {
                "STATUS": self._status,
                "SEQ": lambda: self.seq_snapshot,
                "APPLIED_SEQ": lambda: cmd.applied_seq,
                "FAULT_SEQ": lambda: saf.fault_seq,
                "LATE_COMMIT_COUNT": lambda: cmd.late_commit_count,
                "IRQ_OVERRUN_COUNT": lambda: tb.irq_overrun_count,
            },
        )
        # limits written to the bank come into force a clock after they read back:
        # (cycle in force, core model, attribute, value)
        self._pending_limits: list[tuple[int, object, str, int]] = []
        self._next_event_cycle = None  # cached next event of the settled state (None = recompute)

        # the output logs (the cores' own lists, appended as the model advances)
        self.dac_updates = self.dac.updates
        self.dac_frames = self.dac.frames
        self.pwm_loads = self.pwm.loads
        self.active_changes = cmd.active_changes
        self.drive_enable_changes = saf.drive_enable_changes
        self.irq_changes = tb.irq_changes

    # ----------------------------------------------------------------------------------- inputs

    def _decoder(self, axis):
        if not (isinstance(axis, int) and 0 <= axis < self.n_axes):
            raise ModelInputError(f"axis must be in 0..{self.n_axes - 1}, not {axis!r}")
        return self.decoders[axis]

    def set_encoder(self, axis: int, cycle: int, a: int, b: int, index: int = 0) -> None:
        """Raw pin levels of encoder ``axis`` from ``cycle`` (>= :attr:`now`) on."""
        dec = self._decoder(axis)
        check_cycle("encoder event", cycle, max(self.now, dec.last_raw_cycle))
        dec.add_levels(cycle, (a & 1) | (b & 1) << 1 | (index & 1) << 2)

    def add_encoder_events(self, axis: int, events: Iterable[tuple[int, int, int, int]]) -> None:
        """Several ``(cycle, a, b, index)`` level changes of encoder ``axis``, in cycle order."""
        dec = self._decoder(axis)
        last = max(self.now, dec.last_raw_cycle)
        for cycle, a, b, index in events:
            if cycle < last:
                raise ModelInputError(f"encoder event cycle must be >= {last}, not {cycle!r}")
            dec.add_levels(cycle, (a & 1) | (b & 1) << 1 | (index & 1) << 2)
            last = cycle

    def add_encoder_arrays(
        self,
        axis: int,
        cycles: Sequence[int],
        a: Sequence[int],
        b: Sequence[int],
        index: Sequence[int] | None = None,
    ) -> None:
        """Level changes of encoder ``axis`` as parallel sequences: ``cycles`` strictly
        increasing and >= :attr:`now` (and >= 1), ``a``, ``b`` (and ``index``; None = held) the
        levels from each cycle on. The fast way to feed long edge streams."""
        dec = self._decoder(axis)
        first = max(self.now, dec.last_raw_cycle + 1, 1)
        bad = dec.add_level_arrays(cycles, a, b, index, first)
        if bad is not None:  # the events before it are taken
            earliest = max(first, dec.last_raw_cycle + 1)
            raise ModelInputError(f"encoder event cycles must increase from {earliest} on, not {bad!r}")

    def set_estop(self, cycle: int, estop_n: int) -> None:
        """Raw ``estop_n`` pin level (active low) from ``cycle`` (>= :attr:`now`) on."""
        check_cycle("estop", cycle, max(self.now, self.safety.last_raw_estop_cycle))
        self.safety.add_estop(cycle, estop_n)
        self._next_event_cycle = None

    def read(self, cycle: int, addr: int) -> int:
        """Read request in ``cycle``: the 32-bit word as it is in ``cycle`` (acked in ``cycle + 2``;
        an unmapped address raises BUS_ERROR.unmapped_read from ``cycle + 2``)."""
        bank = self.bank
        bank.request(cycle, self.now)
        if self.now < cycle:
            self._advance(cycle)
        value = bank.read(addr, cycle + WRITE_EFFECT_CYCLES)
        nxt = self._next_event_cycle
        if nxt is not None and nxt > cycle:  # nothing happens in `cycle` (the common case)
            self._jump(cycle + 1)
        else:
            self._advance(cycle + 1)
        return value

    def write(self, cycle: int, addr: int, value: int, sel: int = 0xF) -> None:
        """Write request in ``cycle`` (``sel``: byte enables); effective from ``cycle + 2``.

        Inputs of ``cycle + 1`` (the wait state) may still be given after the call."""
        self.bank.request(cycle, self.now)
        self._advance(cycle + 1)
        self.bank.stage(cycle + WRITE_EFFECT_CYCLES, addr, value, sel)

    def advance(self, cycle: int) -> None:
        """Bring the model to ``cycle``: every input before it is final from now on."""
        check_cycle("advance", cycle, self.now)
        self._advance(cycle)

    # ---------------------------------------------------------------------------------- queries

    @property
    def irq(self) -> int:
        """irq pin level in cycle :attr:`now`."""
        return self.timebase.irq

    @property
    def next_request_cycle(self) -> int:
        """The earliest cycle the next bus request may name (:attr:`now`, and the bus rules)."""
        return max(self.now, self.bank.last_request_cycle + BUS_ACCESS_CYCLES)

    def next_strobe_cycle(self) -> int | None:
        """The next strobe cycle (>= :attr:`now`) if no register changes; None when stopped.
        An access still in the bank's pipeline is applied first (:attr:`now` moves to its effect
        cycle)."""
        if self.bank.staged is not None:
            self._advance(max(self.now, self.bank.staged[0]))
        if not self.timebase.enable:
            return None
        return self.timebase.next_strobe_cycle(self.now)

    def flush_pwm(self, cycle: int) -> None:
        """Advance to ``cycle`` and complete :attr:`pwm_loads` for every period whose compares
        were sampled before it."""
        self.advance(max(cycle, self.now))
        self.pwm.advance(cycle)

    def pwm_pins(self, end: int) -> list[tuple[int, int, int, int]]:
        """``(cycle, pwm_h, pwm_l, dir)`` pin words (bit i = axis i) at every change before
        ``end``, rebuilt clock by clock from the loads, the safe state and PWM_CONFIG (slow)."""
        self.flush_pwm(end)
        return self.pwm.pins(end, self.drive_enable_changes)

    def _status(self):
        safe = self.safety.safe(self.now)
        tb, saf = self.timebase, self.safety
        bits = {
            "irq_pending": tb.irq,
            "safe": safe,
            "drive_enable": saf.drive_on,
            "fault_watchdog": saf.fault_watchdog,
            "fault_estop": saf.fault_estop,
            "commit_pending": self.command.commit_pending,
            "bus_error": int(self.bank.bus_error != 0),
            "dac_busy": int(self.dac.busy(self.now)),
            "armed": saf.armed,
            "watchdog_locked": self.bank.locked,
        }
        lsb = self._status_lsb
        word = 0
        for name, v in bits.items():
            word |= v << lsb[name]
        return word

    # ---------------------------------------------------------------------------- bus effects

    def _apply_bus_stage(self, effect_cycle):
        """Bring the model to ``effect_cycle`` of the access in the bank's pipeline and apply it."""
        self._run_to(effect_cycle)
        self._next_event_cycle = None
        written = self.bank.apply_staged(self.now)
        if written is not None:
            self._written(written.register.name, written.axis, self.bank.words[written.address])

    def _written(self, name, axis, word):
        """RW register ``name`` (of ``axis``) holds ``word`` from now on: tell the core using it."""
        now = self.now
        if name == "COMMAND":
            self.command.write_shadow(axis, word, now)
        elif name == "CONTROL":
            self.timebase.enable = word & self._enable_mask
        elif name == "SAMPLE_PERIOD_CYCLES":
            self.timebase.period_cycles = word
        elif name == "APPLY_DELAY_CYCLES":
            in_force = now + APPLY_DELAY_LATENCY_CYCLES
            self._pending_limits.append((in_force, self.command, "apply_delay_cycles", word))
        elif name == "WATCHDOG_STROBES":
            in_force = now + WATCHDOG_STROBES_LATENCY_CYCLES
            self._pending_limits.append((in_force, self.safety, "watchdog_strobes", word))
        elif name == "DAC_SCLK_DIV":
            self.dac.sclk_div = word
        elif name == "PWM_TOP_CYCLES":
            self.pwm.advance(now)
            self.pwm.top_cycles_in = word
        elif name == "PWM_CONFIG":
            self.pwm.config_changes.append((now, word))
        elif name == "FILTER_CYCLES":
            self.decoders[axis].set_filter(now + FILTER_COPY_CYCLES, word)

    # -------------------------------------------------------------------------------- scheduler

    def _advance(self, target):
        staged = self.bank.staged
        if staged is not None and staged[0] <= target:
            self._apply_bus_stage(staged[0])
        self._run_to(target)

    def _run_to(self, target):
        while self.now < target:
            nxt = self._next_event_cycle
            if nxt is None:
                nxt = self._next_event_cycle = self._next_event()
            if nxt >= target:
                self._jump(target)
                return
            if nxt > self.now:
                self._jump(nxt)
            self._step()
            self._next_event_cycle = None

    def _next_event(self):
        """The first cycle >= now whose step changes more than the sample phase."""
        now = self.now
        trigger_cycle = self.bank.trigger_cycle
        if trigger_cycle == now or self._pending_limits:
            return now
        tb = self.timebase
        saf, cmd = self.safety, self.command
        if any(cmd.active) and saf.safe(now):
            return now  # the safe state zeroes the active set
        nxt = min(tb.next_event(now), cmd.next_event(now, tb), saf.next_event(now), self.dac.next_event(now))
        if now < trigger_cycle < nxt:
            nxt = trigger_cycle
        return nxt

    def _jump(self, cycle):
        """Move a settled state from cycle now to ``cycle`` <= the next event: only the sample
        phase and the e-stop synchroniser change."""
        self.timebase.jump(cycle - self.now)
        self.now = cycle
        if cycle >= self.safety.next_estop_cycle:
            self.safety.sync_estop(cycle)
        self.safety.log_drive_enable(cycle)  # the e-stop or the clock watchdog may drop the drive

    def _step(self):
        """Registers of cycle now + 1 from those of cycle now (every core but the lazy ones)."""
        now = self.now
        tb, cmd, bank = self.timebase, self.command, self.bank
        phase, seq = tb.phase_cycles, tb.seq
        strobe = tb.enable and phase == 0
        trigger = bank.trigger_bits if bank.trigger_cycle == now else 0
        applied = cmd.applied
        if strobe:
            self._latch_snapshots(now, seq)
        if trigger:
            self._pulse_decoders(now, trigger)
        tb.step(now, strobe, trigger & self._irq_ack)
        saf = self.safety
        active = cmd.active
        cmd.step(now, phase, seq, trigger & self._commit)
        drive_off = not saf.drive_on or saf.safe(now)
        safe, safe_rise = saf.step(now, strobe, applied, seq, trigger & self._clear_faults)
        if safe:
            cmd.zero(now)
        if trigger & self._lock:
            bank.locked = 1
        self.dac.step(now, drive_off, applied or safe_rise, active, trigger & self._dac_reinit)
        self.now = now = now + 1
        if self._pending_limits:
            for cycle, core, attribute, value in self._pending_limits:
                if cycle <= now:
                    setattr(core, attribute, value)
            self._pending_limits = [p for p in self._pending_limits if p[0] > now]
        if now >= saf.next_estop_cycle:
            saf.sync_estop(now)
        saf.step_drive(now, trigger & self._arm, applied)

    def _latch_snapshots(self, now, seq):
        """The strobe's edge: every axis' decoder outputs of cycle ``now`` into its registers."""
        ic, gc, if_, gf, ia, il, dr = self._enc_lsb
        snapshots = self.bank.axis_snapshots
        for axis, dec in enumerate(self.decoders):
            (
                position,
                edge_period,
                edge_age,
                illegal_count,
                glitch_count,
                illegal_flag,
                glitch_flag,
                index_armed,
                index_latched,
                index_position,
                direction,
            ) = dec.outputs(now)
            errors = illegal_count << ic | glitch_count << gc
            status = (
                illegal_flag << if_
                | glitch_flag << gf
                | index_armed << ia
                | index_latched << il
                | direction << dr
            )
            snapshots[axis] = (position, edge_period, edge_age, errors, status, index_position)
        self.seq_snapshot = (seq + 1) & U32_MASK

    def _pulse_decoders(self, now, trigger):
        """TRIGGER's clear_enc_errors and index_arm pulses in cycle ``now``."""
        if trigger & self._clear_enc_errors:
            for dec in self.decoders:
                dec.clear(now)
        arm = trigger >> self._index_arm_lsb
        for axis, dec in enumerate(self.decoders):
            if arm >> axis & 1:
                dec.arm(now)
