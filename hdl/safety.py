"""Safety monitor: command watchdogs (strobe count and clocks), e-stop input, sticky fault records,
and the armed drive enable."""

from amaranth import C, Cat, Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.kept import kept, kept_eq
from deltaservo.hdl.regmap import DEFAULT_WATCHDOG_STROBES, WATCHDOG_TIMEOUT_BITS

__all__ = [
    "SafetyMonitor",
    "SafetyParameterError",
    "ESTOP_RESPONSE_CYCLES",
    "WATCHDOG_RESPONSE_CYCLES",
    "WATCHDOG_STROBES_LATENCY_CYCLES",
    "timeout_trip_cycle",
]

#: Cycles from the cycle in which ``estop_n`` reads 0 (set before the clock edge) to the first
#: cycle with ``safe`` = 1: the 2-FF synchroniser. An asynchronous fall adds < 1 clock of phase.
ESTOP_RESPONSE_CYCLES = 2

#: Cycles from the strobe that ends the N-th period without an applied commit to the first
#: cycle with ``safe`` = 1.
WATCHDOG_RESPONSE_CYCLES = 1

#: Clocks from a new ``watchdog_strobes`` input value to the watchdog using it (the compare then
#: starts at flip-flops, UP5K Fmax).
WATCHDOG_STROBES_LATENCY_CYCLES = 1

_U16_MAX = (1 << 16) - 1


def timeout_trip_cycle(last_applied_cycle: int | None, timeout_cycles: int) -> int:
    """First cycle with ``safe`` = 1 from the clock watchdog alone: ``timeout_cycles`` (T) after
    reset (``last_applied_cycle`` None), or T + 1 after the cycle ``applied`` was last high."""
    return timeout_cycles if last_applied_cycle is None else last_applied_cycle + 1 + timeout_cycles


# The clock watchdog counts with a maximal-length 24-bit LFSR (x^24 + x^23 + x^22 + x^17 + 1,
# period 2^24 - 1): its state moves through shifts alone, so the count costs one XOR LUT instead
# of a 24-bit decrementer, the reload is a synchronous set/reset of each flip-flop, and the expiry
# is one compare against the state T - 1 steps after the seed, computed here at build time.
_LFSR_TAPS = (23, 22, 21, 16)  # bit indices of x^24, x^23, x^22, x^17
_LFSR_SEED = 1
_LFSR_MASK = (1 << WATCHDOG_TIMEOUT_BITS) - 1


def _lfsr_step(state):
    fb = 0
    for tap in _LFSR_TAPS:
        fb ^= state >> tap & 1
    return (state << 1 | fb) & _LFSR_MASK


def _lfsr_jump(state, steps):
    """The state ``steps`` LFSR steps after ``state`` (GF(2) matrix power: fast for any count)."""
    n = WATCHDOG_TIMEOUT_BITS
    # column j of the step matrix: the image of basis state 1 << j
    cols = [_lfsr_step(1 << j) for j in range(n)]

    def apply(cols_, v):
        out = 0
        for j in range(n):
            if v >> j & 1:
                out ^= cols_[j]
        return out

    result = state
    while steps:
        if steps & 1:
            result = apply(cols, result)
        cols = [apply(cols, c) for c in cols]  # the matrix squared
        steps >>= 1
    return result


class SafetyParameterError(ValueError):
    """A :class:`SafetyMonitor` constructor argument out of range."""


class SafetyMonitor(wiring.Component):
    """Forces every output to its safe state on an e-stop or when commands stop arriving.

    Inputs
    ------
    strobe : In(1)
        Sample strobe (one-clock pulse) from the timebase.
    applied : In(1)
        Pulse from :class:`~deltaservo.hdl.command.CommandPath` when a new command set took
        effect.
    seq : In(32)
        Strobe sequence number from the timebase (recorded in ``fault_seq``).
    watchdog_strobes : In(16)
        N: trip when N consecutive sample periods (strobe to strobe) end without an
        ``applied`` pulse; an ``applied`` in the strobe cycle counts for the period that the
        strobe ends. Reset and a disabled watchdog count as an applied commit, so the period
        in which the watchdog is switched on (or reset ends) is never counted as empty.
        0 = watchdog off. The N in force in a cycle is the input of the cycle before
        (``WATCHDOG_STROBES_LATENCY_CYCLES`` = 1; in cycle 0 ``watchdog_strobes_init``).
        Trip latency: ``safe`` is 1 in the cycle after that N-th strobe
        (``WATCHDOG_RESPONSE_CYCLES``), ``fault_watchdog`` the cycle after that.
    estop_n : In(1)
        Raw asynchronous e-stop pin, active low, 2-FF synchronised (synchroniser init 1,
        not reset). Response: ``safe`` is 1 ``ESTOP_RESPONSE_CYCLES`` = 2 cycles after the
        first cycle whose clock edge samples the pin low.
    (clock watchdog)
        No input or register can switch it off or change it: it restarts at reset and at every
        ``applied`` pulse and counts every clock whatever the strobe does; ``safe`` is 1 from the
        T-th cycle after reset (T = ``watchdog_timeout_cycles``, a build parameter), or the
        (T + 1)-th after the last ``applied``, until an ``applied`` (:func:`timeout_trip_cycle`).
        Its fault flag is ``fault_watchdog``.
    clear : In(1)
        Pulse: clear each sticky fault whose cause is gone (e-stop: synchronised pin high;
        watchdog: an ``applied`` pulse since the trip, or N = 0). A fault whose cause
        persists stays set.
    arm : In(1)
        Pulse: arm the drives (``armed`` from the next cycle), unless ``safe`` is 1 in the next
        cycle. The first ``applied`` in a later cycle while armed turns the drive on.

    Outputs
    -------
    safe : Out(1)
        1 = force every output to its safe state (DAC 0 V code, PWM low, drives off).
        The OR of the sticky faults and of their live causes (flip-flops), so it rises one
        cycle before the matching ``fault_*`` flag. 0 after reset.
    armed : Out(1)
        1 from the cycle after an accepted ``arm`` until ``safe``; reset 0.
    drive_enable_n : Out(1), reset 1
        Drive enable pin, active low, a flip-flop: 0 (drives on) from the cycle after an
        ``applied`` pulse that found ``armed`` = 1, back to 1 in the same cycle as ``safe``
        rises (one cycle later for a strobe-watchdog trip, when ``fault_watchdog`` rises). 1
        through and after reset, and after any fault until arm + a fresh applied set.
    fault_watchdog, fault_estop : Out(1)
        Sticky fault flags, set one cycle after their cause first shows; reset 0.
    fault_seq : Out(32)
        ``seq`` when the first fault since the last fault-free cycle was recorded (the edge
        that sets its flag). For a watchdog trip that is the number of the tripping strobe.

    Parameters
    ----------
    lookahead : bool, default False
        True: the watchdog compare ``missed >= N`` is made one clock early into a flip-flop,
        also from ``watchdog_strobes_next: In(16)`` (the value ``watchdog_strobes`` holds in
        the next cycle, e.g. the register bank's lookahead port). The outputs are the same,
        clock for clock, as with False when that input is what it says.
    watchdog_strobes_init : int 0..65535, default the map's WATCHDOG_STROBES reset
        The N in force in cycle 0 (the bank's reset value).
    watchdog_timeout_cycles : int 1..2**24 - 1
        T of the clock watchdog (the map's constant WATCHDOG_TIMEOUT_CYCLES).
    estop_filter_cycles : int 0..65535, default 0 (off)
        N >= 2: the synchronised e-stop must read low for N consecutive clocks before it
        counts (``safe`` then ``ESTOP_RESPONSE_CYCLES + N - 1`` cycles after the first clock
        whose edge samples the pin low); a shorter low pulse is ignored. 0 and 1: no filter.
    """

    def __init__(
        self,
        *,
        lookahead=False,
        watchdog_strobes_init=DEFAULT_WATCHDOG_STROBES,
        watchdog_timeout_cycles=1_000_000,
        estop_filter_cycles=0,
    ):
        if not isinstance(lookahead, bool):
            self._MustUse__silence = True  # a rejected instance is not an unused design
            raise SafetyParameterError(f"lookahead must be True or False, not {lookahead!r}")
        if (
            isinstance(watchdog_strobes_init, bool)
            or not isinstance(watchdog_strobes_init, int)
            or not 0 <= watchdog_strobes_init <= _U16_MAX
        ):
            self._MustUse__silence = True
            raise SafetyParameterError(
                f"watchdog_strobes_init must be an integer in 0..65535, not {watchdog_strobes_init!r}"
            )
        t_max = (1 << WATCHDOG_TIMEOUT_BITS) - 1
        if (
            isinstance(watchdog_timeout_cycles, bool)
            or not isinstance(watchdog_timeout_cycles, int)
            or not 1 <= watchdog_timeout_cycles <= t_max
        ):
            self._MustUse__silence = True
            raise SafetyParameterError(
                f"watchdog_timeout_cycles must be an integer in 1..{t_max}, not {watchdog_timeout_cycles!r}"
            )
        if (
            isinstance(estop_filter_cycles, bool)
            or not isinstance(estop_filter_cycles, int)
            or not 0 <= estop_filter_cycles <= _U16_MAX
        ):
            self._MustUse__silence = True
            raise SafetyParameterError(
                f"estop_filter_cycles must be an integer in 0..65535, not {estop_filter_cycles!r}"
            )
        self.estop_filter_cycles = estop_filter_cycles
        self.lookahead = lookahead
        self._wd_init = watchdog_strobes_init
        self.watchdog_timeout_cycles = watchdog_timeout_cycles
        members = {
            "strobe": In(1),
            "applied": In(1),
            "seq": In(32),
            "watchdog_strobes": In(16),
            "estop_n": In(1),
            "clear": In(1),
            "arm": In(1),
            "safe": Out(1),
            "armed": Out(1),
            "drive_enable_n": Out(1, init=1),
            "fault_watchdog": Out(1),
            "fault_estop": Out(1),
            "fault_seq": Out(32),
        }
        if lookahead:
            members["watchdog_strobes_next"] = In(16)
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()

        # 2-FF synchroniser written out (not reset): its first stage is the next value of the
        # second, which the registered safe needs
        estop_s1 = Signal(init=1, reset_less=True, attrs={"async_reg": 1})
        estop_n_sync = Signal(init=1, reset_less=True, attrs={"async_reg": 1})
        m.d.sync += [estop_s1.eq(self.estop_n), estop_n_sync.eq(estop_s1)]

        # Consecutive sample periods ended without an applied commit; `fed` remembers an
        # applied pulse in the running period so its closing strobe does not count. Reset and
        # a disabled watchdog count as fed: the first (partial) period is never held against
        # the firmware.
        missed = Signal(16)
        fed = Signal(init=1)
        # The N in force is the input of the cycle before (WATCHDOG_STROBES_LATENCY_CYCLES).
        if self.lookahead:
            # N != 0 as a flip-flop, from this cycle's input (no 16-bit OR in front of the
            # counter's enables)
            wd_on = Signal(init=int(self._wd_init != 0))
            wd_on_next = kept(m, "wd_on_next", self.watchdog_strobes != 0)
            m.d.sync += wd_on.eq(wd_on_next)
            # -N of the next cycle in flip-flops of its own (no reset: loaded every clock; in
            # cycle 0 the compare below cannot matter, missed_next is 0 there), so the >= carry
            # chains start at flip-flops with no LUT in front: for N >= 1, x >= N is the carry
            # of x + (-N), x + 1 >= N that of x + (-N) + 1 (N = 0 is masked by wd_on_next).
            n_neg = Signal(16, reset_less=True)
            m.d.sync += n_neg.eq(-self.watchdog_strobes_next)
            at_max = Signal()  # missed == 65535, kept by the three cases below
            # missed_next is 0, missed or missed + 1: both compares side by side, selected in
            # the same three cases, so neither the incrementer nor the selection sits in front
            # of a carry chain.
            ge_next = Signal()

            def at_least_next_n(x, plus_one):
                if plus_one:
                    return (Cat(C(1, 1), x) + Cat(C(1, 1), n_neg))[17]
                return (x + n_neg)[16]
        else:
            n_eff = Signal(16, init=self._wd_init)
            m.d.sync += n_eff.eq(self.watchdog_strobes)
            wd_on = n_eff != 0
            at_max = missed == _U16_MAX
        missed_next = Signal(16)
        m.d.comb += missed_next.eq(missed)
        with m.If(~wd_on | self.applied):
            m.d.comb += missed_next.eq(0)
            if self.lookahead:
                m.d.comb += ge_next.eq(0)
                m.d.sync += at_max.eq(0)
        with m.Elif(self.strobe & ~fed & ~at_max):
            m.d.comb += missed_next.eq(missed + 1)
            if self.lookahead:
                m.d.comb += ge_next.eq(at_least_next_n(missed, True))
                m.d.sync += at_max.eq(kept_eq(m, "missed_almost_max", missed, _U16_MAX - 1))
        with m.Else():
            if self.lookahead:
                m.d.comb += ge_next.eq(at_least_next_n(missed, False))
        m.d.sync += missed.eq(missed_next)

        with m.If(~wd_on):
            m.d.sync += fed.eq(1)
        with m.Elif(self.strobe):
            m.d.sync += fed.eq(0)
        with m.Elif(self.applied):
            m.d.sync += fed.eq(1)

        # the strobe watchdog's cause as a flip-flop, from next values
        wd_cause = Signal()
        if self.lookahead:
            wd_cause_next = wd_on_next & ge_next
        else:
            wd_cause_next = (self.watchdog_strobes != 0) & (missed_next >= self.watchdog_strobes)
        m.d.sync += wd_cause.eq(wd_cause_next)

        # Clock watchdog: the LFSR is at the seed in the cycle after reset or an applied set, k
        # steps on k clocks later; the cause is set by the edge that leaves step T - 1 and stays
        # until the next applied set (the LFSR runs on; its next pass comes 2^24 - 1 clocks later).
        lfsr = Signal(WATCHDOG_TIMEOUT_BITS, init=_LFSR_SEED)
        fb = lfsr[_LFSR_TAPS[0]] ^ lfsr[_LFSR_TAPS[1]] ^ lfsr[_LFSR_TAPS[2]] ^ lfsr[_LFSR_TAPS[3]]
        with m.If(self.applied):
            m.d.sync += lfsr.eq(_LFSR_SEED)
        with m.Else():
            m.d.sync += lfsr.eq(Cat(fb, lfsr[:-1]))
        expiry = _lfsr_jump(_LFSR_SEED, self.watchdog_timeout_cycles - 1)
        tmo_cause = Signal()
        tmo_next = ~self.applied & (tmo_cause | kept_eq(m, "tmo_expiry", lfsr, expiry))
        m.d.sync += tmo_cause.eq(tmo_next)

        if self.estop_filter_cycles >= 2:
            # run: consecutive synchronised-low clocks up to this one, saturating at N
            n_f = self.estop_filter_cycles
            run = Signal(range(n_f + 1))
            estop_cause = Signal()
            with m.If(estop_s1):
                m.d.sync += run.eq(0)
            with m.Elif(run != n_f):
                m.d.sync += run.eq(run + 1)
            estop_cause_next = ~estop_s1 & (run >= n_f - 1)
            m.d.sync += estop_cause.eq(estop_cause_next)
        else:
            estop_cause = ~estop_n_sync
            estop_cause_next = ~estop_s1
        any_cause_wd = wd_cause | tmo_cause

        any_fault = self.fault_watchdog | self.fault_estop
        with m.If(~any_fault & (any_cause_wd | estop_cause)):
            m.d.sync += self.fault_seq.eq(self.seq)

        # Set wins over clear, so a clear is refused exactly while the cause persists.
        fwd_next = any_cause_wd | (self.fault_watchdog & ~self.clear)
        fes_next = estop_cause | (self.fault_estop & ~self.clear)
        m.d.sync += [self.fault_watchdog.eq(fwd_next), self.fault_estop.eq(fes_next)]

        # armed and the drive enable pin: flip-flops loaded from next values, so the pin rises in
        # the same cycle as safe and never glitches; a strobe-watchdog trip reaches them through
        # its fault flag, one cycle after safe (its cause's compare is a carry chain: no LUTs after
        # it, UP5K Fmax)
        m.d.comb += self.safe.eq(any_fault | wd_cause | tmo_cause | estop_cause)
        off_next = fwd_next | fes_next | tmo_next | estop_cause_next
        armed_next = ~off_next & (self.armed | self.arm)
        on_next = ~off_next & (~self.drive_enable_n | (self.armed & self.applied))
        m.d.sync += [self.armed.eq(armed_next), self.drive_enable_n.eq(~on_next)]
        return m
