"""Bit-true, event-driven Python model of :class:`~deltaservo.hdl.top.ServoCore` (no simulator).

The model reproduces, cycle for cycle, what the processor reads on the Wishbone bus and what the
plant gets from the pins, but jumps over the clocks in which nothing happens, so a 1 s closed loop
at 50 MHz costs a few hundred thousand Python operations instead of 50 M simulated clocks.

Time
    Integer ``sync`` clock cycles. Cycle 0 is the first cycle after reset (the Amaranth
    simulator's state before its first clock edge); "in cycle *t*" means set before the clock
    edge that ends cycle *t*. The model only moves forward: every call names a cycle at or after
    :attr:`ServoCoreModel.now`, and inputs for a cycle must be given before the model is asked
    about any later cycle.

Inputs
    * :meth:`~ServoCoreModel.set_encoder` / :meth:`~ServoCoreModel.add_encoder_events` /
      :meth:`~ServoCoreModel.add_encoder_arrays` (fastest): raw ``a, b, index`` pin levels of
      one axis from a cycle on (the level the first synchroniser stage samples at the end of
      that cycle). Levels set for cycle 0 are the resting levels after reset. Clean quadrature
      (one phase changing, the same phase again no sooner than the filter length) is summed in
      bulk; glitches, illegal steps, index changes and filter changes take an exact per-event
      path. Decoders are resolved only when their state is latched (strobe) or touched (clear,
      index arm).
    * :meth:`~ServoCoreModel.set_estop`: raw ``estop_n`` level from a cycle on (1 after reset).
    * :meth:`~ServoCoreModel.write` / :meth:`~ServoCoreModel.read`: one Wishbone B4 classic
      request (``cyc & stb``) in a cycle *n*; a write is in its register from cycle
      *n* + ``WRITE_EFFECT_CYCLES``, a read returns the value the register held in cycle *n*
      (the bank acks it, with that data, after one wait state). A master must wait for the
      ack, so two requests are >= ``BUS_ACCESS_CYCLES`` cycles apart (both from
      :mod:`deltaservo.hdl.regmap`). APPLY_DELAY_CYCLES and WATCHDOG_STROBES act from one clock
      after they read back (``APPLY_DELAY_LATENCY_CYCLES``, ``WATCHDOG_STROBES_LATENCY_CYCLES``).
      Addresses come from :attr:`ServoCoreModel.regmap` (:mod:`deltaservo.hdl.regmap`).

Outputs (lists of records in cycle order, filled as the model advances)
    * :attr:`~ServoCoreModel.dac_updates`: :class:`DacUpdate` per served DAC update: the cycle
      ``start`` was served, the first cycle ``ldac_n`` is low (every channel's output changes
      then, all at once) and the signed codes. :attr:`~ServoCoreModel.dac_frames`: every 24-bit
      SPI frame (init frames included) with the cycle ``sync_n`` falls.
    * :attr:`~ServoCoreModel.pwm_loads`: :class:`PwmLoad` each time the compare set, signs, top
      or off state loaded at a period boundary differs from the previous one (complete up to
      the cycle given to :meth:`~ServoCoreModel.flush_pwm`); :meth:`~ServoCoreModel.pwm_pins`
      rebuilds the pin waveforms cycle by cycle (slow; for verification).
    * :attr:`~ServoCoreModel.active_changes` (command set in force), :attr:`~ServoCoreModel.
      drive_enable_changes`, :attr:`~ServoCoreModel.irq_changes`: ``(cycle, value)``.
    * :meth:`~ServoCoreModel.next_strobe_cycle` predicts the next sample strobe.

Speed (``bench/bench_fpga_model.py``, 1 s at 50 MHz, 1 kHz strobes, 3 axes, firmware reading
    9 registers and writing 4 per period): about 0.22 s CPU with 1e5 encoder edges per second in
    total, 0.35 s with 1e5 per axis (shared 2-core machine, CPython 3.11).

Assumptions
    The hardware version modelled is the one in this tree (``hdl/top.py`` and the cores it
    instantiates); ``tests/test_model.py`` checks the model against the Amaranth simulation of
    it. The model does not store pin waveforms of the DAC SPI or PWM outputs on the hot path,
    only the frames, updates and compare loads that define them. Counters that the hardware
    could only reach after 2**32 cycles (edge timers) saturate as in hardware.
"""

from __future__ import annotations

from bisect import bisect_left
from dataclasses import dataclass

from deltaservo.hdl.command import APPLY_DELAY_LATENCY_CYCLES
from deltaservo.hdl.dac import PU_REF_BIT, REG_DAC, dac_timing, frame_word
from deltaservo.hdl.dac import ADDR_ALL, RANGE_BIPOLAR_10V, REG_POWER, REG_RANGE
from deltaservo.hdl.formats import COMMAND_BITS, COMMAND_FRAC_BITS
from deltaservo.hdl.pwm import MUL_CYCLES_PER_CHANNEL
from deltaservo.hdl.quadrature import FILTER_COPY_CYCLES, INDEX_LATCH_CYCLES, SETTLE_CYCLES
from deltaservo.hdl.safety import WATCHDOG_STROBES_LATENCY_CYCLES
from deltaservo.hdl.regmap import (BUS_ACCESS_CYCLES, DEFAULT_CLK_HZ, DEFAULT_PWM_FREQUENCY_HZ,
                                   DEFAULT_SAMPLE_RATE_HZ, UNMAPPED_READ_VALUE, WRITE_EFFECT_CYCLES,
                                   Access, build_register_map)
from deltaservo.hdl.top import DAC_CHANNELS

__all__ = ["ServoCoreModel", "ModelInputError", "DacUpdate", "DacFrame", "PwmLoad",
           "SYNC_STAGES"]

#: synchroniser flip-flops on every raw input (encoder pins, e-stop)
SYNC_STAGES = 2

_M32 = (1 << 32) - 1
_SAT16 = (1 << 16) - 1
_INF = float("inf")
_CMD_MASK = (1 << COMMAND_BITS) - 1
# raw Gray-code step from (A, B) = levels & 3 to the next: +1 when A leads B, 0 if both changed
_PHASE = {0b00: 0, 0b01: 1, 0b11: 2, 0b10: 3}  # bit 0 = A, bit 1 = B
_BIG = 1 << 40
#: 32-bit write mask of each Wishbone ``sel`` (byte enable) pattern
_SEL_MASK = [sum(0xFF << (8 * i) for i in range(4) if sel >> i & 1) for sel in range(16)]
_GRAY_STEP = [[{1: 1, 3: -1}.get((_PHASE[b] - _PHASE[a]) % 4, 0) for b in range(4)] for a in range(4)]


class ModelInputError(ValueError):
    """An input the model cannot take: out of time order, out of range or against the bus rules."""


@dataclass(frozen=True)
class DacUpdate:
    """One DAC update: ``start`` served in ``start_cycle``, ``ldac_n`` low from ``ldac_cycle``."""

    start_cycle: int
    ldac_cycle: int
    dac: int
    codes: tuple[int, ...]  # signed SQ1.15 per channel (0 while safe)


@dataclass(frozen=True)
class DacFrame:
    """One 24-bit SPI frame of DAC ``dac`` whose ``sync_n`` goes low in ``sync_cycle``."""

    sync_cycle: int
    dac: int
    word: int


@dataclass(frozen=True)
class PwmLoad:
    """Compare set loaded at a period boundary; ``cycle`` is the first cycle of the new period."""

    cycle: int
    top_cycles: int
    off: bool
    compares: tuple[int, ...]
    signs: tuple[int, ...]


def _signed16(v):
    v &= _CMD_MASK
    return v - (1 << COMMAND_BITS) if v >> (COMMAND_BITS - 1) else v


class _Decoder:
    """One QuadratureDecoder, resolved lazily from the raw pin change list.

    Filter-stage events (an accepted level flip, a rejected glitch) are found per pin from run
    durations: a synchronised level that differs from the accepted one from cycle ``s`` on is
    accepted in cycle ``s + n - 1`` (``n = max(filter_cycles, 1)``) unless the pin changes back
    first, which is a glitch in the cycle it changes back. Their effect on the outputs shows 2
    cycles later (decode register, then the output registers).
    """

    __slots__ = ("ev_c", "ev_l", "cum", "initial_levels", "dirty", "n_max", "last_change", "last_index", "raw_lv", "ptr",
                 "p", "L", "oa", "rs", "n", "f_from", "f_queue", "done_x", "last_raw", "position",
                 "direction", "illegal_count", "glitch_count", "illegal_flag", "glitch_flag",
                 "armed", "latched", "index_position", "latch_at", "latch_position", "started", "v_last", "period",
                 "arm_block_u")

    def __init__(self, filter_cycles):
        self.ev_c = []          # synchronised change cycle (raw cycle + 2)
        self.ev_l = []          # pin levels a | b << 1 | index << 2 from that cycle
        # Fast path for clean quadrature (one of A/B changes, the same pin >= n clocks after its
        # previous change): every such change is accepted n - 1 clocks after it arrives, so the
        # position is a prefix sum of the raw Gray-code steps.
        self.cum = [0]          # prefix sums of the raw steps
        self.initial_levels = 0
        self.dirty = []         # indices of events that are not clean for n_max, ascending
        self.n_max = max(filter_cycles, 1)  # largest filter length in effect or queued
        self.last_change = [-_BIG] * 3  # synchronised cycle of each pin's last change
        self.last_index = [-1] * 3            # ... and its event index
        self.raw_lv = 0
        self.ptr = 0
        self.p = 0              # synchronised levels seen so far
        self.L = 0              # accepted levels
        self.oa = [_INF, _INF, _INF]  # accept cycle of each pin's open run
        self.rs = [0, 0, 0]     # start cycle of each pin's open run
        self.n = max(filter_cycles, 1)
        self.f_from = 0
        self.f_queue = []       # (cycle, filter length) not yet reached
        self.done_x = SETTLE_CYCLES  # filter cycles < done_x are resolved
        self.last_raw = -1
        self.position = 0
        self.direction = 0
        self.illegal_count = self.glitch_count = 0
        self.illegal_flag = self.glitch_flag = 0
        self.armed = self.latched = 0
        self.index_position = 0
        self.latch_at, self.latch_position = _INF, 0  # a pending index latch: first cycle it shows
        self.started = False
        self.v_last = 0
        self.period = 0
        self.arm_block_u = -1

    def add(self, cycle, levels):
        if cycle == 0 and self.last_raw <= 0:
            self.p = self.L = self.raw_lv = self.initial_levels = levels  # loaded while settling
            self.last_raw = 0
            return
        c = cycle + SYNC_STAGES
        ev_c = self.ev_c
        if cycle == self.last_raw and ev_c and ev_c[-1] == c:
            self._pop_last()  # a second level for the same cycle replaces the first
        self.last_raw = cycle
        prev = self.raw_lv
        ch = levels ^ prev
        if not ch:
            return
        idx = len(ev_c)
        lc, li, n_max = self.last_change, self.last_index, self.n_max
        if ch == 1 or ch == 2:
            k = ch >> 1
            if c - lc[k] < n_max:  # this change cuts the pin's previous run short
                self._mark(li[k])
                self.dirty.append(idx)
            lc[k], li[k] = c, idx
        else:
            for k in (0, 1, 2):
                if ch >> k & 1:
                    if c - lc[k] < n_max:
                        self._mark(li[k])
                    lc[k], li[k] = c, idx
            self.dirty.append(idx)
        ev_c.append(c)
        self.ev_l.append(levels)
        cum = self.cum
        cum.append(cum[-1] + _GRAY_STEP[prev & 3][levels & 3])
        self.raw_lv = levels

    def add_many(self, cycles, a, b, index, first):
        """:meth:`add` for many changes, inlined: ``cycles`` must increase from ``first`` (>= 1);
        ``index`` None holds the index level. Returns the first bad cycle, or None."""
        ev_c, ev_l, cum = self.ev_c, self.ev_l, self.cum
        lc, li, n_max = self.last_change, self.last_index, self.n_max
        prev = self.raw_lv
        total = cum[-1]
        step = _GRAY_STEP
        idx = len(ev_c)
        last = first - 1
        bad = None
        hold = prev & 4
        if index is None:
            levels = [(va & 1) | (vb & 1) << 1 | hold for va, vb in zip(a, b)]
        else:
            levels = [(va & 1) | (vb & 1) << 1 | (vi & 1) << 2 for va, vb, vi in zip(a, b, index)]
        for cycle, lv in zip(cycles, levels):
            if cycle <= last:
                bad = cycle
                break
            last = cycle
            ch = lv ^ prev
            if not ch:
                continue
            c = cycle + SYNC_STAGES
            if ch == 1 or ch == 2:
                k = ch >> 1
                if c - lc[k] < n_max:
                    self._mark(li[k])
                    self.dirty.append(idx)
                lc[k] = c
                li[k] = idx
            else:
                for k in (0, 1, 2):
                    if ch >> k & 1:
                        if c - lc[k] < n_max:
                            self._mark(li[k])
                        lc[k], li[k] = c, idx
                self.dirty.append(idx)
            ev_c.append(c)
            ev_l.append(lv)
            total += step[prev & 3][lv & 3]
            cum.append(total)
            prev = lv
            idx += 1
        self.raw_lv = prev
        if last >= first:
            self.last_raw = last
        return bad

    def _mark(self, k):
        dirty = self.dirty
        if k < self.ptr or (dirty and dirty[-1] == k):
            return
        if not dirty or dirty[-1] < k:
            dirty.append(k)
        else:
            i = bisect_left(dirty, k)
            if i == len(dirty) or dirty[i] != k:
                dirty.insert(i, k)

    def _pop_last(self):
        """Drop the last event (same-cycle replacement). Marks it left on earlier events stay:
        a spare mark only sends a clean event down the exact slow path."""
        idx = len(self.ev_c) - 1
        ch = self.ev_l[idx] ^ (self.ev_l[idx - 1] if idx else self.initial_levels)
        self.ev_c.pop()
        self.ev_l.pop()
        self.cum.pop()
        if self.dirty and self.dirty[-1] == idx:
            self.dirty.pop()
        self.raw_lv = self.ev_l[-1] if self.ev_l else self.initial_levels
        for k in (0, 1, 2):
            if ch >> k & 1:
                self.last_index[k], self.last_change[k] = self._last_change_before(idx, k)

    def _levels(self, k):
        return self.ev_l[k] if k >= 0 else self.initial_levels

    def _last_change_before(self, idx, k):
        """(index, cycle) of the last event before idx that changed pin k."""
        j = idx - 1
        while j >= 0 and not ((self.ev_l[j] ^ self._levels(j - 1)) >> k & 1):
            j -= 1
        return (j, self.ev_c[j]) if j >= 0 else (-1, -_BIG)

    def _rescan(self):
        """Rebuild the dirty list of the unprocessed events for the current n_max."""
        ev_c, ev_l, ptr, n_max = self.ev_c, self.ev_l, self.ptr, self.n_max
        lc, li = [0] * 3, [0] * 3
        for k in (0, 1, 2):
            li[k], lc[k] = self._last_change_before(ptr, k)
        dirty = set()
        prev = self._levels(ptr - 1)
        for idx in range(ptr, len(ev_c)):
            c, lv = ev_c[idx], ev_l[idx]
            ch = lv ^ prev
            prev = lv
            if not (ch == 1 or ch == 2):
                dirty.add(idx)
            for k in (0, 1, 2):
                if ch >> k & 1:
                    if c - lc[k] < n_max:
                        dirty.add(idx)
                        dirty.add(li[k])
                    lc[k], li[k] = c, idx
        self.dirty = sorted(d for d in dirty if d >= ptr)

    def set_filter(self, cycle, filter_cycles):
        n = max(filter_cycles, 1)
        self.f_queue.append((cycle, n))
        if n > self.n_max:
            self._reclassify(max([n] + [q[1] for q in self.f_queue] + [self.n]))

    def _reclassify(self, n_max):
        self.n_max = n_max
        self._rescan()

    def resolve(self, X):
        """Apply every filter-stage event in cycles < X."""
        if X <= self.done_x:
            return
        ev_c, ev_l = self.ev_c, self.ev_l
        nev = len(ev_c)
        i = self.ptr
        oa = self.oa
        fq = self.f_queue
        while True:
            if oa[0] == _INF and oa[1] == _INF and oa[2] == _INF and i < nev:
                # fast path over clean events accepted before X (and before a filter change)
                n = self.n
                lim = X if not fq or fq[0][0] >= X else fq[0][0]
                j = bisect_left(ev_c, lim - n + 1, i)
                dirty = self.dirty
                d = bisect_left(dirty, i)
                if d < len(dirty) and dirty[d] < j:
                    j = dirty[d]
                if j > i:
                    cum = self.cum
                    self.position = (self.position + cum[j] - cum[i]) & _M32
                    last = j - 1
                    self.direction = int(cum[j] > cum[last])
                    v = ev_c[last] + n + 1
                    if j - i >= 2:
                        self.period = min(ev_c[last] - ev_c[last - 1], _M32)
                    elif self.started:
                        self.period = min(v - self.v_last, _M32)
                    self.started = True
                    self.v_last = v
                    self.p = self.L = ev_l[last]
                    i = j
            c = ev_c[i] if i < nev else _INF
            a0, a1, a2 = oa
            amin = a0 if a0 < a1 else a1
            if a2 < amin:
                amin = a2
            x = c if c < amin else amin
            if fq and fq[0][0] <= x and fq[0][0] < X:
                w, n = fq.pop(0)
                self.n, self.f_from = n, w
                for k in range(3):
                    if oa[k] != _INF:
                        oa[k] = max(w, self.rs[k] + n - 1)
                self.ptr = i
                self._reclassify(max([q[1] for q in fq] + [n]))
                continue
            if x >= X:
                break
            acc = gl = 0
            pre = self.L
            if c == x:
                lv = ev_l[i]
                i += 1
                ch = lv ^ self.p
                self.p = lv
                if ch:
                    for k in (0, 1, 2):
                        if ch >> k & 1:
                            if oa[k] != _INF:
                                gl += 1
                                oa[k] = _INF
                            else:
                                s = x + self.n - 1
                                oa[k] = s if s > self.f_from else self.f_from
                                self.rs[k] = x
            if oa[0] == x:
                acc |= 1
                oa[0] = _INF
            if oa[1] == x:
                acc |= 2
                oa[1] = _INF
            if oa[2] == x:
                acc |= 4
                oa[2] = _INF
            if acc:
                self.L = pre ^ acc
            if acc or gl:
                self._apply(x, acc, gl, pre)
        self.ptr = i
        self.done_x = X

    def _apply(self, x, acc, gl, pre):
        if gl:
            self.glitch_count = min(self.glitch_count + gl, _SAT16)
            self.glitch_flag = 1
        ab = acc & 3
        if ab == 3:
            if self.illegal_count != _SAT16:
                self.illegal_count += 1
            self.illegal_flag = 1
        elif ab:
            la, lb = pre & 1, pre >> 1 & 1
            up = (la == lb) if ab == 1 else (la != lb)  # A leading B counts up
            self.position = (self.position + (1 if up else -1)) & _M32
            self.direction = int(up)
            v = x + 2
            if self.started:
                self.period = min(v - self.v_last, _M32)
            self.started = True
            self.v_last = v
        if acc & 4 and not pre & 4 and x + 1 != self.arm_block_u and self.armed:
            # disarmed from x + 2; the copy edge ends x + 2, so the latch shows from x + 3
            self.armed = 0
            self.latch_at, self.latch_position = x + 2 + INDEX_LATCH_CYCLES, self.position

    def _latch(self, t, flag=True):
        """Complete a pending index latch whose copy edge ended before cycle t."""
        if self.latch_at <= t:
            self.index_position = self.latch_position
            self.latched |= flag
            self.latch_at = _INF

    def arm(self, t):
        self.resolve(t - 1)
        self._latch(t)
        self._latch(t + 1, flag=False)  # its copy edge is the arm's: the arm wins over the flag
        self.armed, self.latched = 1, 0
        self.arm_block_u = t

    def clear(self, t):
        self.resolve(t - 1)
        self.illegal_count = self.glitch_count = 0
        self.illegal_flag = self.glitch_flag = 0

    def outputs(self, t):
        """(position, edge_period, edge_age, illegal, glitch, ill_flag, gl_flag, armed, latched,
        index_position, direction) as the decoder drives them in cycle t."""
        self.resolve(t - 1)
        self._latch(t)
        age = min(t - self.v_last if self.started else t, _M32)
        return (self.position, self.period, age, self.illegal_count, self.glitch_count,
                self.illegal_flag, self.glitch_flag, self.armed, self.latched,
                self.index_position, self.direction)


class ServoCoreModel:
    """Event-driven bit-true model of ``ServoCore(n_axes, clk_hz, output, ...)``.

    Same parameters as :class:`~deltaservo.hdl.top.ServoCore` (bad values raise the same
    ``ValueError``). See the module docstring for the time convention, inputs and outputs.
    """

    def __init__(self, n_axes: int = 3, clk_hz: int = DEFAULT_CLK_HZ, output: str = "both", *,
                 sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                 pwm_frequency_hz: float = DEFAULT_PWM_FREQUENCY_HZ,
                 dac_internal_reference: bool = True, estop_filter_cycles: int = 0,
                 pwm_active_low: int = 0, watchdog_timeout_cycles: int | None = None):
        rm = build_register_map(n_axes, clk_hz, output, sample_rate_hz=sample_rate_hz,
                                pwm_frequency_hz=pwm_frequency_hz,
                                dac_internal_reference=dac_internal_reference,
                                watchdog_timeout_cycles=watchdog_timeout_cycles)
        self.regmap = rm
        self.n_axes = n = n_axes
        self._by_addr = rm.by_address()
        self._addr_mask = (1 << rm.addr_width) - 1
        self._rw = {p.address: p.register.reset for p in rm.registers if p.register.access is Access.RW}
        self._fields = {}
        for name in ("TRIGGER", "STATUS", "BUS_ERROR", "ENC_ERRORS", "ENC_STATUS", "CONTROL", "PWM_CONFIG"):
            if name in rm:
                self._fields[name] = {f.name: f for f in rm.definition(name).fields}
        ft = self._fields["TRIGGER"]
        self._m_ack = ft["irq_ack"].mask
        self._m_commit = ft["commit"].mask
        self._m_clear = ft["clear_faults"].mask
        self._m_clear_enc = ft["clear_enc_errors"].mask
        self._m_arm = ft["arm"].mask
        self._m_lock = ft["lock_watchdog"].mask
        self._m_reinit = ft["dac_reinit"].mask if "dac_reinit" in ft else 0
        self._arm_lsb = ft["index_arm"].lsb
        self._m_enable = self._fields["CONTROL"]["enable"].mask
        fb = self._fields["BUS_ERROR"]
        self._e_unmapped_read = fb["unmapped_read"].mask
        self._e_unmapped_write = fb["unmapped_write"].mask
        self._e_ro_write = fb["ro_write"].mask
        for reg in ("ENC_ERRORS", "ENC_STATUS"):
            for fname, f in self._fields[reg].items():
                setattr(self, "_lsb_" + fname, f.lsb)

        def reset(name):
            return rm.definition(name).reset if name in rm else 0

        self.now = 0
        self.t = 0
        self._last_req = -BUS_ACCESS_CYCLES
        self._bus_stage = None  # (effect cycle, addr or None for an unmapped read, value, sel)
        # RW registers the cores read (mirrors of self._rw)
        self._enable = reset("CONTROL") & self._m_enable
        self._period = reset("SAMPLE_PERIOD_CYCLES")
        self._apply_delay = reset("APPLY_DELAY_CYCLES")  # the one in force
        self._wd_n = reset("WATCHDOG_STROBES")  # the one in force
        self._tmo_T = reset("WATCHDOG_TIMEOUT_CYCLES")  # fixed by the build
        self._tmo_at = self._tmo_T  # first cycle of the clock watchdog's cause
        self._wd_locked = 0
        self._armed = self._drive_on = 0  # both 0 whenever safe (kept so by _log_safe)
        self._limits_new = []  # (cycle it comes into force, attribute, value) after a write
        self._sclk_div = reset("DAC_SCLK_DIV")
        self._pwm_top = reset("PWM_TOP_CYCLES")
        self._cmd_reg = [[0, 0, 0] for _ in range(n)]  # (value before, value from, from cycle)
        self._bus_error = 0
        self._trig_at, self._trig_val = -1, 0
        # timebase
        self._ph, self._last_phase, self._seq, self._irq, self._ovr = 0, 1, 0, 0, 0
        # command path
        self._pending, self._staged, self._active = 0, (0,) * n, (0,) * n
        self._applied, self._applied_seq, self._late = 0, 0, 0
        # safety
        self._missed, self._fed, self._fwd, self._fes, self._fault_seq, self._safe_d = 0, 1, 0, 0, 0, 0
        self._estop_ev = []  # (cycle, level) of the e-stop cause's input: synchronised, filtered
        self._estop_raw = []  # (synchronised cycle, level)
        self._estop_filter = estop_filter_cycles
        self._pwm_inv = pwm_active_low
        self._estop_ptr = 0
        self._estop_sync = 1
        self._estop_last_raw = -1
        # snapshot registers
        self._seq_snap = 0
        self._snap = [(0,) * 6 for _ in range(n)]
        self._dec = [_Decoder(reset("FILTER_CYCLES")) for _ in range(n)]
        # DACs: one AD5754R per 4 axes
        self.n_dacs = -(-n // DAC_CHANNELS) if rm.has_dac else 0
        self._dac_ch = [min(DAC_CHANNELS, n - j * DAC_CHANNELS) for j in range(self.n_dacs)]
        self._dac_owed = [0] * self.n_dacs
        self._dac_start = [0] * self.n_dacs
        self._dac_reinit_owed = [0] * self.n_dacs
        self._dac_reinit = [0] * self.n_dacs
        self._dac_timing = dac_timing(clk_hz)
        self._dac_power = [(1 << n_ch) - 1 | (1 << PU_REF_BIT if dac_internal_reference else 0)
                           for n_ch in self._dac_ch]
        self._dac_idle = [_INF] * self.n_dacs  # first cycle a start can be served
        self._dac_pu_go = [_INF] * self.n_dacs  # cycle the init's 0 V update is served
        self.dac_updates: list[DacUpdate] = []
        self.dac_frames: list[DacFrame] = []
        for j in range(self.n_dacs):
            self._dac_init(j, 0)
        # PWM (lazy: advanced to each change of its inputs)
        self._has_pwm = rm.has_pwm
        self._pw_tt, self._pw_T, self._pw_off = 0, 1, True
        self._pw_cmp, self._pw_sign = (0,) * n, (0,) * n
        self._pw_mul = None
        self._pw_mul_cycles = MUL_CYCLES_PER_CHANNEL * n + 1
        self.pwm_loads: list[PwmLoad] = []
        self._pwm_config_changes = [(0, reset("PWM_CONFIG"))]
        # logs
        self.active_changes: list[tuple[int, tuple[int, ...]]] = []
        self.drive_enable_changes: list[tuple[int, int]] = [(0, 0)]
        self.irq_changes: list[tuple[int, int]] = [(0, 0)]
        self._safe_log = 0
        self._nxt = None  # cached next event cycle of the settled state (None = recompute)
        self._readers = {p.address: self._make_reader(p) for p in rm.registers}

    # ----------------------------------------------------------------------------------- inputs

    def _check_cycle(self, name, cycle, earliest):
        if isinstance(cycle, bool) or not isinstance(cycle, int) or cycle < earliest:
            raise ModelInputError(f"{name} cycle must be an integer >= {earliest}, not {cycle!r}")

    def set_encoder(self, axis: int, cycle: int, a: int, b: int, index: int = 0) -> None:
        """Raw pin levels of encoder ``axis`` from ``cycle`` (>= :attr:`now`) on."""
        if not (isinstance(axis, int) and 0 <= axis < self.n_axes):
            raise ModelInputError(f"axis must be in 0..{self.n_axes - 1}, not {axis!r}")
        dec = self._dec[axis]
        self._check_cycle("encoder event", cycle, max(self.now, dec.last_raw))
        dec.add(cycle, (a & 1) | (b & 1) << 1 | (index & 1) << 2)

    def add_encoder_events(self, axis: int, events) -> None:
        """Several ``(cycle, a, b, index)`` level changes of encoder ``axis``, in cycle order."""
        if not (isinstance(axis, int) and 0 <= axis < self.n_axes):
            raise ModelInputError(f"axis must be in 0..{self.n_axes - 1}, not {axis!r}")
        dec = self._dec[axis]
        last = max(self.now, dec.last_raw)
        for cycle, a, b, index in events:
            if cycle < last:
                raise ModelInputError(f"encoder event cycle must be >= {last}, not {cycle!r}")
            dec.add(cycle, (a & 1) | (b & 1) << 1 | (index & 1) << 2)
            last = cycle

    def add_encoder_arrays(self, axis: int, cycles, a, b, index=None) -> None:
        """Level changes of encoder ``axis`` as parallel sequences: ``cycles`` strictly
        increasing and >= :attr:`now` (and >= 1), ``a``, ``b`` (and ``index``; None = held) the
        levels from each cycle on. The fast way to feed long edge streams."""
        if not (isinstance(axis, int) and 0 <= axis < self.n_axes):
            raise ModelInputError(f"axis must be in 0..{self.n_axes - 1}, not {axis!r}")
        dec = self._dec[axis]
        first = max(self.now, dec.last_raw + 1, 1)
        bad = dec.add_many(cycles, a, b, index, first)
        if bad is not None:  # the events before it are taken
            earliest = max(first, dec.last_raw + 1)
            raise ModelInputError(f"encoder event cycles must increase from {earliest} on, not {bad!r}")

    def set_estop(self, cycle: int, estop_n: int) -> None:
        """Raw ``estop_n`` pin level (active low) from ``cycle`` (>= :attr:`now`) on."""
        self._check_cycle("estop", cycle, max(self.now, self._estop_last_raw))
        raw = self._estop_raw
        c = cycle + SYNC_STAGES
        if raw and raw[-1][0] == c:
            raw.pop()
        raw.append((c, estop_n & 1))
        self._estop_last_raw = cycle
        if self._estop_filter < 2:
            self._estop_ev = raw
        else:  # a low run counts from its N-th clock; shorter runs vanish (the consumed prefix stays)
            n_f, ev, level, since = self._estop_filter, [], 1, 0
            for at, v in raw:
                if v == level:
                    continue
                if v == 0:
                    since = at
                elif at - since >= n_f:
                    ev += [(since + n_f - 1, 0), (at, 1)]
                level = v
            if level == 0:
                ev.append((since + n_f - 1, 0))
            self._estop_ev = ev
        self._nxt = None

    def _bus_request(self, cycle):
        earliest = self._last_req + BUS_ACCESS_CYCLES
        if earliest < self.now:
            earliest = self.now
        if cycle.__class__ is not int or cycle < earliest:  # Wishbone: wait for the ack
            self._check_cycle("bus request", cycle, earliest)
        self._last_req = cycle

    def read(self, cycle: int, addr: int) -> int:
        """Read request in ``cycle``: the 32-bit word as it is in ``cycle`` (acked in ``cycle + 2``;
        an unmapped address raises BUS_ERROR.unmapped_read from ``cycle + 2``)."""
        self._bus_request(cycle)
        if self.t < cycle:
            self._advance(cycle)
        reader = self._readers.get(addr & self._addr_mask)
        if reader is None:
            value = UNMAPPED_READ_VALUE
            self._bus_stage = (cycle + WRITE_EFFECT_CYCLES, None, 0, 0)
        else:
            value = reader()
        self.now = cycle + 1
        return value

    def write(self, cycle: int, addr: int, value: int, sel: int = 0xF) -> None:
        """Write request in ``cycle`` (``sel``: byte enables); effective from ``cycle + 2``.

        Inputs of ``cycle + 1`` (the wait state) may still be given after the call."""
        self._bus_request(cycle)
        self._advance(cycle + 1)
        self.now = cycle + 1
        self._bus_stage = (cycle + WRITE_EFFECT_CYCLES, addr, value, sel)

    def _apply_bus_stage(self):
        """Bring the model to the effect cycle of the access in the bank's pipeline and apply it."""
        at, addr, value, sel = self._bus_stage
        self._bus_stage = None
        self._run_to(at)
        self._nxt = None
        if addr is None:
            self._bus_error |= self._e_unmapped_read
            return
        t = self.t
        placed = self._by_addr.get(addr & self._addr_mask)
        wmask = _SEL_MASK[sel & 0xF]
        wdata = value & wmask
        if placed is None:
            self._bus_error |= self._e_unmapped_write
            return
        reg = placed.register
        if reg.name == "COMMAND":  # the hot path: shadow words, nothing else reads them
            r = self._cmd_reg[placed.axis]
            new = ((self._rw[placed.address] & ~wmask) | wdata) & _CMD_MASK
            self._rw[placed.address] = new
            r[0] = r[1] if t - 1 >= r[2] else r[0]
            r[1], r[2] = new, t
            return
        width_mask = (1 << reg.width) - 1
        if reg.access is Access.RO or (reg.lockable and self._wd_locked):
            self._bus_error |= self._e_ro_write
        elif reg.access is Access.WO:
            self._trig_at, self._trig_val = t, wdata & width_mask
        elif reg.access is Access.W1C:
            self._bus_error &= ~(wdata & width_mask)
        else:
            old = self._rw[placed.address]
            new = ((old & ~wmask) | wdata) & width_mask
            self._rw[placed.address] = new
            self._rw_changed(reg.name, placed.axis, new, t)
        self._log_safe()

    def _rw_changed(self, name, axis, value, t):
        if name == "CONTROL":
            self._enable = value & self._m_enable
        elif name == "SAMPLE_PERIOD_CYCLES":
            self._period = value
        elif name == "APPLY_DELAY_CYCLES":
            self._limits_new.append((t + APPLY_DELAY_LATENCY_CYCLES, "_apply_delay", value))
        elif name == "WATCHDOG_STROBES":
            self._limits_new.append((t + WATCHDOG_STROBES_LATENCY_CYCLES, "_wd_n", value))
        elif name == "DAC_SCLK_DIV":
            self._sclk_div = value
        elif name == "PWM_TOP_CYCLES":
            self._pwm_advance(t)
            self._pwm_top = value
        elif name == "PWM_CONFIG":
            self._pwm_config_changes.append((t, value))
        elif name == "FILTER_CYCLES":
            self._dec[axis].set_filter(t + FILTER_COPY_CYCLES, value)
        elif name == "COMMAND":
            r = self._cmd_reg[axis]
            r[0] = r[1] if t - 1 >= r[2] else r[0]  # the value before this write (seen in t - 1)
            r[1], r[2] = value, t

    def advance(self, cycle: int) -> None:
        """Bring the model to ``cycle``: every input before it is final from now on."""
        self._check_cycle("advance", cycle, self.now)
        self._advance(cycle)
        self.now = cycle

    # ---------------------------------------------------------------------------------- queries

    @property
    def irq(self) -> int:
        """irq pin level in cycle :attr:`now` (after :meth:`advance`)."""
        return self._irq

    def next_strobe_cycle(self) -> int | None:
        """The next strobe cycle (>= :attr:`now`) if no register changes; None when stopped.
        An access still in the bank's pipeline is applied first (:attr:`now` moves to its effect
        cycle)."""
        if self._bus_stage is not None:
            self.now = max(self.now, self._bus_stage[0])
        self._advance(self.now)
        if not self._enable:
            return None
        return self.t if self._ph == 0 else self.t + self._last_phase - self._ph + 1

    def flush_pwm(self, cycle: int) -> None:
        """Advance to ``cycle`` and complete :attr:`pwm_loads` for every period whose compares
        were sampled before it."""
        self.advance(max(cycle, self.now))
        self._pwm_advance(cycle)

    def _make_reader(self, placed):
        """A function returning the word a read of ``placed`` gets in the current cycle."""
        reg = placed.register
        if reg.access is Access.WO:
            return lambda: 0
        if reg.constant:
            return lambda v=reg.reset: v
        if reg.access is Access.RW:
            return lambda rw=self._rw, a=placed.address: rw[a]
        if placed.axis is not None:
            return lambda s=self._snap, ax=placed.axis, i=_SNAP_INDEX[reg.name]: s[ax][i]
        return lambda p=placed: self._read_value(p)

    def _read_value(self, placed):
        reg = placed.register
        name = reg.name
        if reg.access is Access.WO:
            return 0
        if reg.constant:
            return reg.reset
        if reg.access is Access.RW:
            return self._rw[placed.address]
        if reg.access is Access.W1C:
            return self._bus_error
        if placed.axis is not None:
            return self._snap[placed.axis][_SNAP_INDEX[name]]
        if name == "STATUS":
            return self._status()
        if name == "SEQ":
            return self._seq_snap
        if name == "APPLIED_SEQ":
            return self._applied_seq
        if name == "FAULT_SEQ":
            return self._fault_seq
        if name == "LATE_COMMIT_COUNT":
            return self._late
        if name == "IRQ_OVERRUN_COUNT":
            return self._ovr
        raise AssertionError(f"register {name} not modelled")  # a new register in the map

    def _safe_now(self):
        wd_cause = self._wd_n != 0 and self._missed >= self._wd_n
        return int(bool(self._fwd or self._fes or wd_cause or self.t >= self._tmo_at
                        or not self._estop_sync))

    def _status(self):
        f = self._fields["STATUS"]
        safe = self._safe_now()
        t = self.t
        busy = any(t < idle for idle in self._dac_idle)
        bits = {"irq_pending": self._irq, "safe": safe, "drive_enable": int(self._drive_on and not safe),
                "fault_watchdog": self._fwd, "fault_estop": self._fes,
                "commit_pending": self._pending, "bus_error": int(self._bus_error != 0),
                "dac_busy": int(busy), "armed": int(self._armed and not safe),
                "watchdog_locked": self._wd_locked}
        word = 0
        for name, v in bits.items():
            word |= v << f[name].lsb
        return word

    def _log_safe(self):
        """Disarm on the safe state and log the drive enable level (1 = drives on)."""
        if self._safe_now():
            self._armed = self._drive_on = 0
        if self._drive_on != self._safe_log:
            self._safe_log = self._drive_on
            self.drive_enable_changes.append((self.t, self._drive_on))

    # -------------------------------------------------------------------------------- scheduler

    def _advance(self, target):
        if self._bus_stage is not None and self._bus_stage[0] <= target:
            self._apply_bus_stage()
        self._run_to(target)

    def _run_to(self, target):
        while self.t < target:
            h = self._nxt
            if h is None:
                h = self._nxt = self._next_event()
            if h >= target:
                self._jump(target)
                return
            if h > self.t:
                self._jump(h)
            self._step()
            self._nxt = None

    def _next_event(self):
        t = self.t
        if self._trig_at == t or self._applied or self._limits_new:
            return t
        ph = self._ph
        if self._enable:
            if ph == 0:
                return t
            nxt = t + self._last_phase - ph + 1
        else:
            if ph != 0:
                return t
            nxt = _INF
        if self._pending:
            d = self._apply_delay
            if d == 0 or ph == d:
                return t
            if self._enable and ph < d <= self._last_phase:
                nxt = min(nxt, t + d - ph)
        wd_n = self._wd_n
        if wd_n == 0:
            if self._missed or not self._fed:
                return t
            wd_cause = False
        else:
            wd_cause = self._missed >= wd_n
        est = not self._estop_sync
        tmo = t >= self._tmo_at
        if ((wd_cause or tmo) and not self._fwd) or (est and not self._fes):
            return t
        safe = self._fwd or self._fes or wd_cause or tmo or est
        if bool(safe) != bool(self._safe_d) or (safe and any(self._active)):
            return t
        if not tmo:
            nxt = min(nxt, self._tmo_at)
        for j, owed in enumerate(self._dac_owed):
            if self._dac_start[j] or self._dac_reinit[j] or self._dac_pu_go[j] == t:
                return t
            nxt = min(nxt, self._dac_pu_go[j])
            if self._dac_reinit_owed[j]:
                owed = 1
            if owed:
                s = self._dac_idle[j]
                if s <= t:
                    return t
                nxt = min(nxt, s)
        if self._trig_at > t:
            nxt = min(nxt, self._trig_at)
        if self._estop_ptr < len(self._estop_ev):
            nxt = min(nxt, self._estop_ev[self._estop_ptr][0])
        return nxt

    def _jump(self, t2):
        """Move a settled state from cycle self.t to t2 <= the next event: only the sample phase
        advances (safe_d already equals safe, or the state would not be settled)."""
        if self._enable:
            self._ph += t2 - self.t
            if self._ph == self._last_phase + 1:
                self._ph = 0
        self.t = t2
        ev = self._estop_ev
        if self._estop_ptr < len(ev) and ev[self._estop_ptr][0] <= t2:
            self._update_estop()
        self._log_safe()

    def _update_estop(self):
        ev, i, t = self._estop_ev, self._estop_ptr, self.t
        while i < len(ev) and ev[i][0] <= t:
            self._estop_sync = ev[i][1]
            i += 1
        self._estop_ptr = i

    def _shadow(self, axis, t):
        r = self._cmd_reg[axis]
        return r[1] if t - 1 >= r[2] else r[0]

    def _step(self):
        """Registers of cycle t + 1 from those of cycle t (every core but the lazy ones)."""
        t = self.t
        en = self._enable
        ph = self._ph
        strobe = en and ph == 0
        trig = self._trig_val if self._trig_at == t else 0
        ack = trig & self._m_ack
        commit = trig & self._m_commit
        seq = self._seq
        applied = self._applied

        if strobe:  # snapshot: every axis' outputs in cycle t, on the edge that ends it
            for i, dec in enumerate(self._dec):
                o = dec.outputs(t)
                errors = o[3] << self._lsb_illegal_count | o[4] << self._lsb_glitch_count
                status = (o[5] << self._lsb_illegal_flag | o[6] << self._lsb_glitch_flag
                          | o[7] << self._lsb_index_armed | o[8] << self._lsb_index_latched
                          | o[10] << self._lsb_direction)
                self._snap[i] = (o[0], o[1], o[2], errors, status, o[9])
            self._seq_snap = (seq + 1) & _M32
        if trig:
            if trig & self._m_lock:
                self._wd_locked = 1
            if trig & self._m_clear_enc:
                for dec in self._dec:
                    dec.clear(t)
            arm = trig >> self._arm_lsb
            for i, dec in enumerate(self._dec):
                if arm >> i & 1:
                    dec.arm(t)

        # timebase
        if not en or ph == self._last_phase:
            ph_n = 0
        else:
            ph_n = ph + 1
        if strobe:
            p = self._period
            self._last_phase = 1 if p < 2 else p - 1
            self._seq = (seq + 1) & _M32
            if self._irq and not ack and self._ovr != _SAT16:
                self._ovr += 1
            if not self._irq:
                self._irq = 1
                self.irq_changes.append((t + 1, 1))
        elif ack and self._irq:
            self._irq = 0
            self.irq_changes.append((t + 1, 0))

        # command path
        d = self._apply_delay
        apply_now = self._pending and (d == 0 or ph == d)
        active_old = self._active
        if apply_now:
            self._pwm_advance(t + 1)
            self._active = self._staged
            self._applied_seq = seq
            self._pending = 0
            self.active_changes.append((t + 1, self._active))
        self._applied = int(bool(apply_now))
        if commit:
            self._staged = tuple(_signed16(self._shadow(i, t)) for i in range(self.n_axes))
            self._pending = 1
            if d != 0 and ph >= d and self._late != _SAT16:
                self._late += 1

        # safety monitor
        wd_n = self._wd_n
        wd_on = wd_n != 0
        missed, fed = self._missed, self._fed
        wd_cause = wd_on and missed >= wd_n
        tmo = t >= self._tmo_at
        if applied:  # the clock watchdog reloads T
            self._tmo_at = t + 1 + self._tmo_T
        wd_cause = wd_cause or tmo
        est = not self._estop_sync
        any_fault = self._fwd or self._fes
        safe = bool(any_fault or wd_cause or est)
        if safe and any(self._active):  # the active set goes to 0 while safe (an apply is dropped)
            self._pwm_advance(t + 1)
            zeros = self._active = (0,) * self.n_axes
            log = self.active_changes
            if log and log[-1][0] == t + 1:
                log.pop()
            if not log or log[-1][1] != zeros:
                log.append((t + 1, zeros))
        if not any_fault and (wd_cause or est):
            self._fault_seq = seq
        if wd_cause:
            self._fwd = 1
        elif trig & self._m_clear:
            self._fwd = 0
        if est:
            self._fes = 1
        elif trig & self._m_clear:
            self._fes = 0
        if not wd_on or applied:
            self._missed = 0
        elif strobe and not fed and missed != _SAT16:
            self._missed = missed + 1
        if not wd_on:
            self._fed = 1
        elif strobe:
            self._fed = 0
        elif applied:
            self._fed = 1
        safe_rise = safe and not self._safe_d
        self._safe_d = int(safe)
        armed_old, on_old = self._armed, self._drive_on

        # DAC update requests: owed after an apply or the start of the safe state; a registered
        # start one clock after owed meets an idle DAC, served with the codes of its own cycle
        for j in range(self.n_dacs):
            start, reinit = self._dac_start[j], self._dac_reinit[j]
            if start:
                lo = j * DAC_CHANNELS
                off = safe or not on_old
                self._dac_serve(j, t, (0,) * self._dac_ch[j] if off else active_old[lo:lo + self._dac_ch[j]])
            elif reinit:
                self._dac_init(j, t)
            elif self._dac_pu_go[j] == t:
                self._dac_pu_go[j] = _INF
                self._dac_serve(j, t, (0,) * self._dac_ch[j])
            self._dac_start[j] = self._dac_reinit[j] = 0
            free = t >= self._dac_idle[j] and not start and not reinit
            if self._dac_reinit_owed[j] and free:
                self._dac_reinit[j], self._dac_reinit_owed[j] = 1, 0
            elif self._dac_owed[j] and free:
                self._dac_start[j], self._dac_owed[j] = 1, 0
            if applied or safe_rise:
                self._dac_owed[j] = 1
            if trig & self._m_reinit:
                self._dac_reinit_owed[j] = 1

        self._ph = ph_n
        self.t = t = t + 1
        if self._limits_new:  # limits written to the bank come into force a clock after they read back
            for cycle, attribute, value in self._limits_new:
                if cycle <= t:
                    setattr(self, attribute, value)
            self._limits_new = [new for new in self._limits_new if new[0] > t]
        self._update_estop()
        # armed and the drive: cleared by _log_safe when safe in cycle t + 1
        self._armed = int(armed_old or bool(trig & self._m_arm))
        self._drive_on = int(on_old or (armed_old and applied))
        self._log_safe()

    def _dac_init(self, j, t):
        """The init sequence begun in cycle t: two frames, the power-up wait, then (served at
        ``_dac_pu_go``) the 0 V update."""
        frame = self._dac_timing.frame_cycles(self._sclk_div)
        self.dac_frames.append(DacFrame(t + 1, j, frame_word(REG_RANGE, ADDR_ALL, RANGE_BIPOLAR_10V)))
        self.dac_frames.append(DacFrame(t + 1 + frame, j, frame_word(REG_POWER, 0, self._dac_power[j])))
        self._dac_pu_go[j] = t + 2 * frame + self._dac_timing.power_up_cycles
        self._dac_idle[j] = _INF

    def _dac_serve(self, j, t, codes):
        h = self._dac_timing.half_cycles(self._sclk_div)
        frame = self._dac_timing.frame_cycles(self._sclk_div)
        for k, code in enumerate(codes):
            self.dac_frames.append(DacFrame(t + 1 + k * frame, j, frame_word(REG_DAC, k, code)))
        ldac = t + 1 + len(codes) * frame
        self.dac_updates.append(DacUpdate(t, ldac, j, tuple(codes)))
        self._dac_idle[j] = ldac + h

    # ------------------------------------------------------------------------------------- PWM

    def _pwm_advance(self, limit):
        """Process every counter turn (duty and top sampling) in cycles < limit."""
        if not self._has_pwm:
            return
        tt = self._pw_tt
        while tt < limit:
            if self._pw_mul is None:
                top_in = self._pwm_top
                top = top_in or 1
                off = top_in == 0
                act = self._active
                cmp = tuple(abs(v) * top >> COMMAND_FRAC_BITS for v in act)
                sign = tuple(int(v < 0) for v in act)
                ready = tt + self._pw_mul_cycles
                if (top == self._pw_T and ready <= tt + top and off == self._pw_off
                        and cmp == self._pw_cmp and sign == self._pw_sign):
                    # steady: every period until limit samples and loads the same set
                    k = -(-(limit - tt) // (2 * top))
                    tt += 2 * top * k
                    continue
                self._pw_mul = (ready, top, off, cmp, sign)
            nb = tt + self._pw_T  # boundary: last cycle of this period
            m = self._pw_mul
            if m[0] <= nb:
                self._pw_mul = None
                _, top, off, cmp, sign = m
                if (top, off, cmp, sign) != (self._pw_T, self._pw_off, self._pw_cmp, self._pw_sign):
                    self.pwm_loads.append(PwmLoad(nb + 1, top, off, cmp, sign))
                self._pw_T, self._pw_off, self._pw_cmp, self._pw_sign = top, off, cmp, sign
            tt = nb + self._pw_T
        self._pw_tt = tt

    def pwm_pins(self, end: int) -> list[tuple[int, int, int, int]]:
        """``(cycle, pwm_h, pwm_l, dir)`` pin words (bit i = axis i) at every change before
        ``end``, rebuilt clock by clock from the loads, the safe state and PWM_CONFIG (slow)."""
        self.flush_pwm(end)
        n = self.n_axes
        loads = [PwmLoad(0, 1, True, (0,) * n, (0,) * n)] + [ld for ld in self.pwm_loads if ld.cycle < end]
        safe_ch = [(c, 1 - v) for c, v in self.drive_enable_changes]
        cfg = self._pwm_config_changes
        fm = self._fields["PWM_CONFIG"]
        inv = self._pwm_inv
        out = [(0, inv, inv, 0)]
        h_prev = [0] * n
        dt = [0] * n
        blocked = 1
        li = si = ci = 0
        ld = loads[0]
        p0 = 0
        safe = 0
        cfgv = cfg[0][1]
        pins = (inv, inv, 0)
        for t in range(end - 1):
            if li + 1 < len(loads) and loads[li + 1].cycle == t:
                li += 1
                ld, p0 = loads[li], t
            while si < len(safe_ch) and safe_ch[si][0] <= t:
                safe = safe_ch[si][1]
                si += 1
            while ci < len(cfg) and cfg[ci][0] <= t:
                cfgv = cfg[ci][1]
                ci += 1
            top = ld.top_cycles
            j = (t - p0) % (2 * top)
            r = top - j if j < top else j - top + 1
            boundary = j == 2 * top - 1
            mode = (cfgv & fm["mode"].mask) >> fm["mode"].lsb
            dead = (cfgv & fm["deadtime_cycles"].mask) >> fm["deadtime_cycles"].lsb
            gate = not (safe or blocked or ld.off)
            hw = lw = dw = 0
            for i in range(n):
                h = r <= ld.compares[i]
                dt_next = dead if h != h_prev[i] else max(dt[i] - 1, 0)
                h_prev[i], dt[i] = h, dt_next
                quiet = dt_next == 0
                if mode:
                    hw |= (gate and h and quiet) << i
                    lw |= (gate and not h and quiet) << i
                else:
                    hw |= (gate and h) << i
                dw |= (gate and ld.signs[i]) << i
            if safe:
                blocked = 1
            elif boundary:
                blocked = 0
            hw, lw = hw ^ inv, lw ^ inv
            if (hw, lw, dw) != pins:
                pins = (hw, lw, dw)
                out.append((t + 1, hw, lw, dw))
        return out


_SNAP_INDEX = {"POSITION": 0, "EDGE_PERIOD_CYCLES": 1, "EDGE_AGE_CYCLES": 2, "ENC_ERRORS": 3,
               "ENC_STATUS": 4, "INDEX_POSITION": 5}
