"""Safety monitor: command watchdog on the sample strobe, e-stop input, sticky fault records."""

from amaranth import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.kept import kept
from deltaservo.hdl.regmap import DEFAULT_WATCHDOG_STROBES

__all__ = ["SafetyMonitor", "SafetyParameterError", "ESTOP_RESPONSE_CYCLES", "WATCHDOG_RESPONSE_CYCLES"]

#: Cycles from the cycle in which ``estop_n`` reads 0 (set before the clock edge) to the first
#: cycle with ``safe`` = 1: the 2-FF synchroniser. An asynchronous fall adds < 1 clock of phase.
ESTOP_RESPONSE_CYCLES = 2

#: Cycles from the strobe that ends the N-th period without an applied commit to the first
#: cycle with ``safe`` = 1.
WATCHDOG_RESPONSE_CYCLES = 1

_U16_MAX = (1 << 16) - 1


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
        0 = watchdog off. Trip latency: ``safe`` is 1 in the cycle after that N-th strobe
        (``WATCHDOG_RESPONSE_CYCLES``), ``fault_watchdog`` the cycle after that.
    estop_n : In(1)
        Raw asynchronous e-stop pin, active low, 2-FF synchronised (synchroniser init 1,
        not reset). Response: ``safe`` is 1 ``ESTOP_RESPONSE_CYCLES`` = 2 cycles after the
        first cycle whose clock edge samples the pin low.
    clear : In(1)
        Pulse: clear each sticky fault whose cause is gone (e-stop: synchronised pin high;
        watchdog: an ``applied`` pulse since the trip, or N = 0). A fault whose cause
        persists stays set.

    Outputs
    -------
    safe : Out(1)
        1 = force every output to its safe state (DAC 0 V code, PWM low, drives off).
        The OR of the sticky faults and of their live causes, so it rises one cycle before
        the matching ``fault_*`` flag. 0 after reset (every command also resets to 0).
    drive_enable : Out(1)
        Inverse of ``safe``.
    fault_watchdog, fault_estop : Out(1)
        Sticky fault flags, set one cycle after their cause first shows; reset 0.
    fault_seq : Out(32)
        ``seq`` when the first fault since the last fault-free cycle was recorded (the edge
        that sets its flag). For a watchdog trip that is the number of the tripping strobe.

    Parameters
    ----------
    lookahead : bool, default False
        True: the watchdog compare ``missed >= N`` is made one clock early into a flip-flop,
        from ``watchdog_strobes_next: In(16)`` (the value ``watchdog_strobes`` holds in the
        next cycle, e.g. the register bank's lookahead port). The outputs are the same, clock
        for clock, as with False when that input is what it says.
    watchdog_strobes_init : int 0..65535, default the map's WATCHDOG_STROBES reset
        With ``lookahead``: the value ``watchdog_strobes`` holds in cycle 0 (the bank's reset
        value), for the flip-flop that mirrors ``watchdog_strobes != 0``.
    """

    def __init__(self, *, lookahead=False, watchdog_strobes_init=DEFAULT_WATCHDOG_STROBES):
        if not isinstance(lookahead, bool):
            self._MustUse__silence = True  # a rejected instance is not an unused design
            raise SafetyParameterError(f"lookahead must be True or False, not {lookahead!r}")
        if isinstance(watchdog_strobes_init, bool) or not isinstance(watchdog_strobes_init, int) \
                or not 0 <= watchdog_strobes_init <= _U16_MAX:
            self._MustUse__silence = True
            raise SafetyParameterError(
                f"watchdog_strobes_init must be an integer in 0..65535, not {watchdog_strobes_init!r}")
        self.lookahead = lookahead
        self._wd_init = watchdog_strobes_init
        members = {
            "strobe": In(1), "applied": In(1), "seq": In(32), "watchdog_strobes": In(16),
            "estop_n": In(1), "clear": In(1),
            "safe": Out(1), "drive_enable": Out(1), "fault_watchdog": Out(1),
            "fault_estop": Out(1), "fault_seq": Out(32),
        }
        if lookahead:
            members["watchdog_strobes_next"] = In(16)
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()

        estop_n_sync = Signal(init=1)
        m.submodules.estop_sync = FFSynchronizer(self.estop_n, estop_n_sync, init=1, stages=2)

        # Consecutive sample periods ended without an applied commit; `fed` remembers an
        # applied pulse in the running period so its closing strobe does not count. Reset and
        # a disabled watchdog count as fed: the first (partial) period is never held against
        # the firmware.
        missed = Signal(16)
        fed = Signal(init=1)
        if self.lookahead:
            # watchdog_strobes != 0 as a flip-flop, from the next value (no 16-bit OR in front of
            # the counter's enables)
            wd_on = Signal(init=int(self._wd_init != 0))
            wd_on_next = kept(m, "wd_on_next", self.watchdog_strobes_next != 0)
            m.d.sync += wd_on.eq(wd_on_next)
        else:
            wd_on = self.watchdog_strobes != 0

        if self.lookahead:
            missed_plus_one = Signal(17, init=1)  # missed + 1, kept by the same three cases below
            at_max = missed_plus_one[16]          # missed == 65535, from a flip-flop
            # reset 0 is exact: missed resets to 0 and 0 >= N only for N = 0 (watchdog off).
            # missed_next is 0, missed or missed + 1: compare the next N against missed and
            # against a register copy of missed + 1 side by side and select in the same three
            # cases, so that neither the incrementer nor the selection sits in front of a
            # compare's carry chain.
            n_next = self.watchdog_strobes_next
            ge_next = Signal()
        else:
            at_max = missed == _U16_MAX
        missed_next = Signal(16)
        m.d.comb += missed_next.eq(missed)
        with m.If(~wd_on | self.applied):
            m.d.comb += missed_next.eq(0)
            if self.lookahead:
                m.d.comb += ge_next.eq(0)
                m.d.sync += missed_plus_one.eq(1)
        with m.Elif(self.strobe & ~fed & ~at_max):
            m.d.comb += missed_next.eq(missed + 1)
            if self.lookahead:
                m.d.comb += ge_next.eq(missed_plus_one >= n_next)
                m.d.sync += missed_plus_one.eq(missed_plus_one + 1)
        with m.Else():
            if self.lookahead:
                m.d.comb += ge_next.eq(missed >= n_next)
        m.d.sync += missed.eq(missed_next)

        with m.If(~wd_on):
            m.d.sync += fed.eq(1)
        with m.Elif(self.strobe):
            m.d.sync += fed.eq(0)
        with m.Elif(self.applied):
            m.d.sync += fed.eq(1)

        if self.lookahead:
            wd_cause = Signal()
            m.d.sync += wd_cause.eq(wd_on_next & ge_next)
        else:
            wd_cause = wd_on & (missed >= self.watchdog_strobes)
        estop_cause = ~estop_n_sync

        any_fault = self.fault_watchdog | self.fault_estop
        with m.If(~any_fault & (wd_cause | estop_cause)):
            m.d.sync += self.fault_seq.eq(self.seq)

        # Set wins over clear, so a clear is refused exactly while the cause persists.
        with m.If(wd_cause):
            m.d.sync += self.fault_watchdog.eq(1)
        with m.Elif(self.clear):
            m.d.sync += self.fault_watchdog.eq(0)
        with m.If(estop_cause):
            m.d.sync += self.fault_estop.eq(1)
        with m.Elif(self.clear):
            m.d.sync += self.fault_estop.eq(0)

        m.d.comb += [
            self.safe.eq(any_fault | wd_cause | estop_cause),
            self.drive_enable.eq(~self.safe),
        ]
        return m
