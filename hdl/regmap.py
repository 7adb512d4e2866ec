"""The register map of :class:`~deltaservo.hdl.top.ServoCore`: data, defined once.

Every consumer (the Wishbone bank, the top level, the C/Markdown/JSON exports, the firmware model,
the tests) reads addresses, widths, fields and reset values from the :class:`RegisterMap` that
:func:`build_register_map` returns; no address is written anywhere else.

Layout (word addresses, 32-bit data): the global registers take consecutive addresses from 0; the
per-axis registers follow in one block per axis at ``axis_base + axis · axis_stride``, where
``axis_stride`` is the per-axis register count rounded up to a power of two and ``axis_base`` the
global count rounded up to a multiple of the stride. Registers whose output kind is not built
(DAC registers in a ``"pwm"`` build, PWM registers in a ``"dac"`` build) are left out, not reserved.

Bus semantics (all registers 32 bits wide on the bus; bits above ``width`` read 0):

- ``RO``  read-only; a write is ignored and sets ``BUS_ERROR.ro_write``.
- ``RW``  read/write storage, byte enables honoured; reads return the stored value.
- ``WO``  write-1-to-pulse: each bit written 1 gives a one-clock pulse to the core; reads return 0.
- ``W1C`` sticky bits set by hardware; writing 1 clears a bit.

A read of an unmapped address returns :data:`UNMAPPED_READ_VALUE` and sets
``BUS_ERROR.unmapped_read``; a write to an unmapped address is ignored and sets
``BUS_ERROR.unmapped_write``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from deltaservo.common.numbers import require_int

__all__ = [
    "Access",
    "Field",
    "Register",
    "PlacedRegister",
    "RegisterMap",
    "RegisterMapError",
    "build_register_map",
    "OUTPUT_KINDS",
    "MAX_AXES",
    "BUS_ACCESS_CYCLES",
    "WRITE_EFFECT_CYCLES",
    "MAGIC",
    "VERSION_MAJOR",
    "VERSION_MINOR",
    "UNMAPPED_READ_VALUE",
    "DEFAULT_CLK_HZ",
    "DEFAULT_SAMPLE_RATE_HZ",
    "DEFAULT_PWM_FREQUENCY_HZ",
    "MIN_PWM_TOP_CYCLES",
    "DAC_SCLK_MAX_HZ",
    "DEFAULT_WATCHDOG_STROBES",
    "DEFAULT_FILTER_CYCLES",
    "DEFAULT_WATCHDOG_TIMEOUT_S",
    "WATCHDOG_TIMEOUT_BITS",
]

#: build options: which command outputs the top instantiates
OUTPUT_KINDS = ("dac", "pwm", "both")
#: most axes one core serves (CONFIG.n_axes is 4 bits; index_arm bits 8..15 of TRIGGER)
MAX_AXES = 8
#: ID register value, ASCII "DSRV"
MAGIC = 0x44535256
VERSION_MAJOR = 1
VERSION_MINOR = 0
#: what a read of an unmapped word address returns
UNMAPPED_READ_VALUE = 0xDEADBEEF
#: Bus timing of the register bank (one wait state): a request in clock n is acked in clock
#: n + BUS_ACCESS_CYCLES - 1 and the next request may start in n + BUS_ACCESS_CYCLES.
BUS_ACCESS_CYCLES = 3
#: A write requested in clock n is in its register (and a TRIGGER pulse is high) in clock
#: n + WRITE_EFFECT_CYCLES; a read returns the register as it is in clock n.
WRITE_EFFECT_CYCLES = 2
DEFAULT_CLK_HZ = 50_000_000
#: reset strobe rate (the paper's 1 kHz sampling)
DEFAULT_SAMPLE_RATE_HZ = 1_000
#: reset PWM frequency
DEFAULT_PWM_FREQUENCY_HZ = 20_000
#: smallest PWM top (counter 0..top..0) the builder accepts: 8 bits of duty resolution
MIN_PWM_TOP_CYCLES = 256
#: AD5754R SCLK limit
DAC_SCLK_MAX_HZ = 30_000_000
#: reset WATCHDOG_STROBES: trip after 10 strobes (10 ms at 1 kHz) without an applied commit
DEFAULT_WATCHDOG_STROBES = 10
#: reset FILTER_CYCLES (60 ns at 50 MHz)
DEFAULT_FILTER_CYCLES = 3
#: default clock watchdog timeout (WATCHDOG_TIMEOUT_CYCLES, a build parameter) in seconds: 2x the
#: strobe watchdog at 1 kHz; it runs from reset, so the firmware has this long to apply its first set
DEFAULT_WATCHDOG_TIMEOUT_S = 0.02
#: width of WATCHDOG_TIMEOUT_CYCLES: at most 2^24 - 1 clocks (335 ms at 50 MHz)
WATCHDOG_TIMEOUT_BITS = 24

_COUNTER_BITS = {"SAMPLE_PERIOD_CYCLES": 32, "PWM_TOP_CYCLES": 16, "DAC_SCLK_DIV": 8}


class RegisterMapError(ValueError):
    """A build parameter the register map cannot represent."""


class Access(enum.Enum):
    RO = "RO"
    RW = "RW"
    WO = "WO"
    W1C = "W1C"


@dataclass(frozen=True)
class Field:
    """A bit range ``[lsb + width - 1 : lsb]`` of a register."""

    name: str
    lsb: int
    width: int
    description: str

    @property
    def msb(self) -> int:
        return self.lsb + self.width - 1

    @property
    def mask(self) -> int:
        """Mask of the field in the register word (already shifted)."""
        return ((1 << self.width) - 1) << self.lsb


@dataclass(frozen=True)
class Register:
    """One register (or one per axis when ``per_axis``).

    ``width`` is the number of implemented low bits; ``reset`` the value after reset (for RO
    registers the value the core shows before its first update); ``snapshot`` marks registers
    latched on the sample strobe; ``signed`` marks two's complement contents; ``constant`` marks
    RO registers fixed by the build (the bank drives them from ``reset``); ``lockable`` marks RW
    registers that become read-only (a write is ignored and sets ``BUS_ERROR.ro_write``) once
    ``TRIGGER.lock_watchdog`` was pulsed, until the next reset.
    """

    name: str
    access: Access
    width: int
    description: str
    fields: tuple[Field, ...] = ()
    reset: int = 0
    per_axis: bool = False
    signed: bool = False
    snapshot: bool = False
    constant: bool = False
    lockable: bool = False

    def __post_init__(self):
        if not 1 <= self.width <= 32:
            raise RegisterMapError(f"register {self.name} width must be 1..32, not {self.width}")
        used = 0
        for f in self.fields:
            if f.msb >= self.width or used & f.mask:
                raise RegisterMapError(f"field {self.name}.{f.name} overlaps or exceeds width {self.width}")
            used |= f.mask
        if not 0 <= self.reset < (1 << self.width):
            raise RegisterMapError(f"register {self.name} reset must fit {self.width} bits, not {self.reset}")

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"register {self.name} has no field {name!r}")


@dataclass(frozen=True)
class PlacedRegister:
    """A register at its word address; ``axis`` is the axis index of a per-axis copy, else None."""

    register: Register
    address: int
    axis: int | None = None

    @property
    def name(self) -> str:
        return self.register.name

    @property
    def label(self) -> str:
        """Unique name: ``POSITION_1`` for axis 1, ``SEQ`` for a global register."""
        return self.name if self.axis is None else f"{self.name}_{self.axis}"


@dataclass(frozen=True)
class RegisterMap:
    """The placed registers of one build (see the module docstring for the layout rules)."""

    n_axes: int
    clk_hz: int
    output: str
    registers: tuple[PlacedRegister, ...]
    axis_base: int
    axis_stride: int
    addr_width: int
    # (name, axis) -> register, built by __post_init__ for get()
    _by_key: dict[tuple[str, int | None], PlacedRegister] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "_by_key", {(p.name, p.axis): p for p in self.registers})

    @property
    def has_dac(self) -> bool:
        return self.output in ("dac", "both")

    @property
    def has_pwm(self) -> bool:
        return self.output in ("pwm", "both")

    def get(self, name: str, axis: int | None = None) -> PlacedRegister:
        """The placed register ``name`` (``axis`` required for, and only for, per-axis registers)."""
        try:
            return self._by_key[(name, axis)]
        except KeyError:
            raise KeyError(f"no register {name!r} with axis={axis} in this map") from None

    def address(self, name: str, axis: int | None = None) -> int:
        return self.get(name, axis).address

    def definition(self, name: str) -> Register:
        """The register definition (shared by all axes) named ``name``."""
        for p in self.registers:
            if p.name == name:
                return p.register
        raise KeyError(f"no register {name!r} in this map")

    def __contains__(self, name: str) -> bool:
        return any(p.name == name for p in self.registers)

    def definitions(self) -> list[Register]:
        """Each register definition once, in address order of first appearance."""
        seen, out = set(), []
        for p in self.registers:
            if p.name not in seen:
                seen.add(p.name)
                out.append(p.register)
        return out

    def by_address(self) -> dict[int, PlacedRegister]:
        return {p.address: p for p in self.registers}


def _f(name, lsb, width, description):
    return Field(name, lsb, width, description)


def _check_int(name, value, lo, hi=None):
    require_int(name, value, lo, hi, error=RegisterMapError)


def _defaults(n_axes, clk_hz, output, sample_rate_hz, pwm_frequency_hz, watchdog_timeout_cycles=None):
    """Parameter-dependent reset values, each checked against its counter width."""
    if not isinstance(sample_rate_hz, (int, float)) or not sample_rate_hz > 0:
        raise RegisterMapError(f"sample_rate_hz must be > 0, not {sample_rate_hz!r}")
    period = round(clk_hz / sample_rate_hz)
    if not 2 <= period < (1 << _COUNTER_BITS["SAMPLE_PERIOD_CYCLES"]):
        raise RegisterMapError(
            f"sample period of {period} cycles (clk_hz={clk_hz}, sample_rate_hz={sample_rate_hz}) "
            f"does not fit the 32-bit strobe counter (2..{(1 << 32) - 1})"
        )
    out = {"SAMPLE_PERIOD_CYCLES": period}
    if output in ("pwm", "both"):
        if not isinstance(pwm_frequency_hz, (int, float)) or not pwm_frequency_hz > 0:
            raise RegisterMapError(f"pwm_frequency_hz must be > 0, not {pwm_frequency_hz!r}")
        top = round(clk_hz / (2 * pwm_frequency_hz))
        if top < MIN_PWM_TOP_CYCLES:
            raise RegisterMapError(
                f"pwm_frequency_hz={pwm_frequency_hz} at clk_hz={clk_hz} gives top={top} cycles, "
                f"below {MIN_PWM_TOP_CYCLES} (8-bit duty resolution)"
            )
        if top >= (1 << _COUNTER_BITS["PWM_TOP_CYCLES"]):
            raise RegisterMapError(
                f"pwm_frequency_hz={pwm_frequency_hz} at clk_hz={clk_hz} gives top={top} cycles, "
                f"which does not fit the 16-bit PWM counter"
            )
        out["PWM_TOP_CYCLES"] = top
    if output in ("dac", "both"):
        div = max(0, math.ceil(clk_hz / (2 * DAC_SCLK_MAX_HZ)) - 1)
        if div >= (1 << _COUNTER_BITS["DAC_SCLK_DIV"]):
            raise RegisterMapError(f"clk_hz={clk_hz} needs DAC sclk_div={div}, which does not fit 8 bits")
        out["DAC_SCLK_DIV"] = div
    if watchdog_timeout_cycles is None:
        watchdog_timeout_cycles = min(
            round(clk_hz * DEFAULT_WATCHDOG_TIMEOUT_S), (1 << WATCHDOG_TIMEOUT_BITS) - 1
        )
    _check_int("watchdog_timeout_cycles", watchdog_timeout_cycles, 1, (1 << WATCHDOG_TIMEOUT_BITS) - 1)
    out["WATCHDOG_TIMEOUT_CYCLES"] = watchdog_timeout_cycles
    return out


def _global_registers(n_axes, clk_hz, output, d, dac_internal_reference=True):
    has_dac, has_pwm = output in ("dac", "both"), output in ("pwm", "both")
    R, A = Register, Access
    regs = [
        R("ID", A.RO, 32, f'Constant magic 0x{MAGIC:08X} (ASCII "DSRV").', reset=MAGIC, constant=True),
        R(
            "VERSION",
            A.RO,
            16,
            "Register-map version.",
            (_f("minor", 0, 8, "minor version"), _f("major", 8, 8, "major version")),
            reset=(VERSION_MAJOR << 8) | VERSION_MINOR,
            constant=True,
        ),
        R(
            "CONFIG",
            A.RO,
            7,
            "Build parameters.",
            (
                _f("n_axes", 0, 4, "number of axes (1..8)"),
                _f("has_dac", 4, 1, "AD5754R outputs built"),
                _f("has_pwm", 5, 1, "PWM outputs built"),
                _f("dac_external_reference", 6, 1, "1 = the AD5754R internal reference stays powered down"),
            ),
            reset=n_axes | (has_dac << 4) | (has_pwm << 5) | ((has_dac and not dac_internal_reference) << 6),
            constant=True,
        ),
        R("CLK_HZ", A.RO, 32, "Clock frequency of the sync domain (Hz).", reset=clk_hz, constant=True),
        R(
            "CONTROL",
            A.RW,
            1,
            "Run control.",
            (_f("enable", 0, 1, "1 = sample strobe runs; 0 = timebase stopped, phase held at 0"),),
        ),
        R(
            "TRIGGER",
            A.WO,
            8 + n_axes,
            "Write 1 to a bit for a one-clock pulse; reads 0.",
            (
                _f("irq_ack", 0, 1, "acknowledge (clear) the sample interrupt"),
                _f(
                    "commit",
                    1,
                    1,
                    "copy all COMMAND shadows into the staged set (applied at the apply point)",
                ),
                _f("clear_faults", 2, 1, "clear watchdog/e-stop faults whose cause is gone"),
                _f("clear_enc_errors", 3, 1, "clear every axis' error counters and sticky flags"),
                _f("arm", 4, 1, "arm the drives (refused while safe): the next applied set turns them on"),
                _f("lock_watchdog", 5, 1, "make WATCHDOG_STROBES read-only until reset"),
                *(
                    (
                        _f(
                            "dac_reinit",
                            6,
                            1,
                            "re-send the AD5754R init frames, wait the power-up time, load 0 V",
                        ),
                    )
                    if has_dac
                    else ()
                ),
                _f("index_arm", 8, n_axes, "bit i arms the index latch of axis i"),
            ),
        ),
        R(
            "STATUS",
            A.RO,
            10,
            "Live status.",
            (
                _f("irq_pending", 0, 1, "sample interrupt pending"),
                _f("safe", 1, 1, "outputs forced to the safe state"),
                _f("drive_enable", 2, 1, "drives on (the drive_enable_n pin is its inverse)"),
                _f("fault_watchdog", 3, 1, "sticky: command watchdog tripped"),
                _f("fault_estop", 4, 1, "sticky: e-stop tripped"),
                _f("commit_pending", 5, 1, "a commit waits for its apply point"),
                _f("bus_error", 6, 1, "OR of the BUS_ERROR bits"),
                _f("dac_busy", 7, 1, "DAC SPI transfer in progress (0 without DAC)"),
                _f(
                    "armed",
                    8,
                    1,
                    "TRIGGER.arm taken and no safe state since (drives on after the next applied set)",
                ),
                _f("watchdog_locked", 9, 1, "TRIGGER.lock_watchdog pulsed since reset"),
            ),
        ),
        R(
            "BUS_ERROR",
            A.W1C,
            3,
            "Sticky bus errors; write 1 to clear.",
            (
                _f(
                    "unmapped_read",
                    0,
                    1,
                    f"read of an unmapped address (returned 0x{UNMAPPED_READ_VALUE:08X})",
                ),
                _f("unmapped_write", 1, 1, "write to an unmapped address (ignored)"),
                _f("ro_write", 2, 1, "write to a read-only register (ignored)"),
            ),
        ),
        R(
            "SAMPLE_PERIOD_CYCLES",
            A.RW,
            32,
            "Strobe period in clocks (>= 2).",
            reset=d["SAMPLE_PERIOD_CYCLES"],
        ),
        R(
            "APPLY_DELAY_CYCLES",
            A.RW,
            32,
            "Apply point in clocks after the strobe; 0 = apply on the clock after commit. "
            "A new value is in force one clock after it reads back.",
        ),
        R(
            "WATCHDOG_STROBES",
            A.RW,
            16,
            "Trip the watchdog after this many strobes without an applied commit; 0 = disabled "
            "(the clock watchdog, WATCHDOG_TIMEOUT_CYCLES, cannot be switched off). "
            "A new value is in force one clock after it reads back. Lockable.",
            reset=DEFAULT_WATCHDOG_STROBES,
            lockable=True,
        ),
        R("SEQ", A.RO, 32, "Number of the strobe that latched the snapshot registers.", snapshot=True),
        R("APPLIED_SEQ", A.RO, 32, "Strobe sequence number when the last commit was applied."),
        R("FAULT_SEQ", A.RO, 32, "Strobe sequence number at the first fault trip."),
        R(
            "LATE_COMMIT_COUNT",
            A.RO,
            16,
            "Commits that arrived after their period's apply point (saturating).",
        ),
        R("IRQ_OVERRUN_COUNT", A.RO, 16, "Strobes that found the interrupt still pending (saturating)."),
    ]
    if has_dac:
        regs.append(
            R(
                "DAC_SCLK_DIV",
                A.RW,
                8,
                "AD5754R SCLK = clk / (2 * (DAC_SCLK_DIV + 1)).",
                reset=d["DAC_SCLK_DIV"],
            )
        )
    if has_pwm:
        regs.append(
            R(
                "PWM_TOP_CYCLES",
                A.RW,
                16,
                "PWM counter top (0..top..0); f_pwm = clk / (2 * top).",
                reset=d["PWM_TOP_CYCLES"],
            )
        )
        regs.append(
            R(
                "PWM_CONFIG",
                A.RW,
                16,
                "PWM output mode.",
                (
                    _f("mode", 0, 1, "0 = sign-magnitude PWM + DIR, 1 = complementary pair"),
                    _f("deadtime_cycles", 8, 8, "dead time of the complementary pair (clocks)"),
                ),
            )
        )
    regs.append(
        R(
            "WATCHDOG_TIMEOUT_CYCLES",
            A.RO,
            WATCHDOG_TIMEOUT_BITS,
            "Clock watchdog T, fixed by the build: counted in clocks from reset and from each "
            "applied command set whatever CONTROL and the strobe do; safe T clocks after reset "
            "or T + 1 after the last applied set.",
            reset=d["WATCHDOG_TIMEOUT_CYCLES"],
            constant=True,
        )
    )
    return regs


def _axis_registers():
    R, A = Register, Access
    return [
        R(
            "POSITION",
            A.RO,
            32,
            "x4 encoder count latched on the strobe (wraps mod 2^32).",
            per_axis=True,
            signed=True,
            snapshot=True,
        ),
        R(
            "EDGE_PERIOD_CYCLES",
            A.RO,
            32,
            "Clocks between the last two accepted edges (saturating), latched.",
            per_axis=True,
            snapshot=True,
        ),
        R(
            "EDGE_AGE_CYCLES",
            A.RO,
            32,
            "Clocks since the last accepted edge (saturating), latched.",
            per_axis=True,
            snapshot=True,
        ),
        R(
            "ENC_ERRORS",
            A.RO,
            32,
            "Encoder error counters (saturating), latched.",
            (
                _f("illegal_count", 0, 16, "illegal transitions (A and B changed together)"),
                _f("glitch_count", 16, 16, "input changes rejected by the glitch filter"),
            ),
            per_axis=True,
            snapshot=True,
        ),
        R(
            "ENC_STATUS",
            A.RO,
            5,
            "Encoder flags, latched.",
            (
                _f("illegal_flag", 0, 1, "sticky: an illegal transition was seen"),
                _f("glitch_flag", 1, 1, "sticky: a glitch was rejected"),
                _f("index_armed", 2, 1, "index latch armed"),
                _f("index_latched", 3, 1, "INDEX_POSITION holds a latched index"),
                _f("direction", 4, 1, "1 = last edge counted up"),
            ),
            per_axis=True,
            snapshot=True,
        ),
        R(
            "INDEX_POSITION",
            A.RO,
            32,
            "Position at the latched index pulse, latched.",
            per_axis=True,
            signed=True,
            snapshot=True,
        ),
        R(
            "FILTER_CYCLES",
            A.RW,
            8,
            "Glitch filter: clocks an input must be stable (0 = off).",
            per_axis=True,
            reset=DEFAULT_FILTER_CYCLES,
        ),
        R(
            "COMMAND",
            A.RW,
            16,
            "Command shadow, SQ1.15 (full scale = ±10 V); applied by TRIGGER.commit.",
            per_axis=True,
            signed=True,
        ),
    ]


def _pow2_at_least(n):
    return 1 << max(0, (n - 1).bit_length())


def build_register_map(
    n_axes: int = 3,
    clk_hz: int = DEFAULT_CLK_HZ,
    output: str = "both",
    *,
    sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
    pwm_frequency_hz: float = DEFAULT_PWM_FREQUENCY_HZ,
    dac_internal_reference: bool = True,
    watchdog_timeout_cycles: int | None = None,
) -> RegisterMap:
    """Assign addresses and reset values for one build.

    ``n_axes`` 1..8; ``clk_hz`` ≥ 1 MHz (integer Hz); ``output`` one of :data:`OUTPUT_KINDS`;
    ``sample_rate_hz`` and ``pwm_frequency_hz`` set the reset values of SAMPLE_PERIOD_CYCLES and
    PWM_TOP_CYCLES; ``dac_internal_reference`` False (an external reference on REFIN) shows in
    CONFIG; ``watchdog_timeout_cycles`` (1 .. 2^24 - 1, default 20 ms of clocks) fixes the clock
    watchdog. Raises :class:`RegisterMapError` (a ValueError) naming the first bad value.
    """
    _check_int("n_axes", n_axes, 1, MAX_AXES)
    _check_int("clk_hz", clk_hz, 1_000_000)
    if clk_hz >= 1 << 32:
        raise RegisterMapError(f"clk_hz must be < 2^32 to fit CLK_HZ, not {clk_hz}")
    if output not in OUTPUT_KINDS:
        raise RegisterMapError(f"output must be one of {', '.join(OUTPUT_KINDS)}, not {output!r}")
    d = _defaults(n_axes, clk_hz, output, sample_rate_hz, pwm_frequency_hz, watchdog_timeout_cycles)
    if not isinstance(dac_internal_reference, bool):
        raise RegisterMapError(
            f"dac_internal_reference must be True or False, not {dac_internal_reference!r}"
        )
    glob = _global_registers(n_axes, clk_hz, output, d, dac_internal_reference)
    axis = _axis_registers()
    stride = _pow2_at_least(len(axis))
    base = -(-len(glob) // stride) * stride
    placed = [PlacedRegister(r, i) for i, r in enumerate(glob)]
    for a in range(n_axes):
        placed += [PlacedRegister(r, base + a * stride + i, a) for i, r in enumerate(axis)]
    top = base + n_axes * stride
    return RegisterMap(
        n_axes=n_axes,
        clk_hz=clk_hz,
        output=output,
        registers=tuple(placed),
        axis_base=base,
        axis_stride=stride,
        addr_width=max(1, (top - 1).bit_length()),
    )
