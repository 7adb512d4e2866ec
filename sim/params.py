"""Physical parameters of the delta robot and its drives: the one place that holds them.

Every value is SI, with its unit in its name, and has a finite range (each table's ``_RANGES``,
reasons in its docstring) checked before anything else. The defaults are the set of
``/work/shared/notes/control.md`` (see ``docs/robot.md`` for sources and reasons); a TOML file
overrides any subset of them (:func:`load_params`, example in ``docs/examples/robot.toml``).
A bad value raises :class:`ParamsError` (a :class:`ValueError`) with one line naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from deltaservo.common.numbers import require_int, require_number
from deltaservo.hdl.formats import COMMAND_FULL_SCALE_V, POSITION_BITS

__all__ = [
    "ParamsError",
    "Geometry",
    "Masses",
    "Drive",
    "Encoder",
    "Timing",
    "RobotParams",
    "load_params",
    "MAX_PLANT_RATE_HZ",
    "MAX_COUNTS_PER_REV",
]


class ParamsError(ValueError):
    """A parameter value, key, table or file is wrong; the message is one line naming it."""


#: highest plant (and control) rate: 100 kHz, a 10 µs step, the DAC's settling time
MAX_PLANT_RATE_HZ = 100_000
#: most encoder counts per joint turn: a turn either way fits the signed 32-bit position counter
MAX_COUNTS_PER_REV = 1 << (POSITION_BITS - 1)


def _check_ranges(obj: Any, table: str) -> None:
    """Check every field against its type and its range in ``obj._RANGES`` (``name: (lo, hi)``
    closed, or ``(lo, hi, "open")`` for ``lo < value <= hi``), before any other check."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        lo, hi, *how = obj._RANGES[f.name]
        if f.type == "int":
            require_int(f"{table}.{f.name}", value, lo, hi, error=ParamsError)
        else:
            require_number(f"{table}.{f.name}", value, lo, hi, lo_open=bool(how), error=ParamsError)


def _widen(obj: Any) -> None:
    """Store ints given for float fields as floats (after the range checks, so that messages show
    the value as the user wrote it)."""
    for f in dataclasses.fields(obj):
        if f.type == "float":
            object.__setattr__(obj, f.name, float(getattr(obj, f.name)))


def _require(ok: bool, table: str, name: str, rule: str, value: Any) -> None:
    if not ok:
        raise ParamsError(f"{table}.{name} must be {rule}, not {value!r}")


@dataclass(frozen=True)
class Geometry:
    """Link lengths of the rotary delta (symbols of the paper's Fig. 2).

    ``La_m`` upper arm A_i→B_i, ``Lb_m`` forearm B_i→C_i, ``Lh_m`` base radius O→A_i,
    ``Lr_m`` platform radius P→C_i, all in metres, in (0, 2] (rigid links of a table-top to
    industrial delta; the experiments' paths lie 0.3 m below the base). ``Lb_m`` must exceed
    ``Lh_m + La_m - Lr_m`` so that the arms-horizontal pose (θ = 0) is reachable.
    """

    _RANGES: ClassVar[dict[str, tuple]] = {
        "La_m": (0, 2, "open"),
        "Lb_m": (0, 2, "open"),
        "Lh_m": (0, 2, "open"),
        "Lr_m": (0, 2, "open"),
    }

    La_m: float = 0.200
    Lb_m: float = 0.450
    Lh_m: float = 0.135
    Lr_m: float = 0.035

    def __post_init__(self) -> None:
        _check_ranges(self, "geometry")
        reach = abs(self.Lh_m + self.La_m - self.Lr_m)
        _require(
            self.Lb_m > reach,
            "geometry",
            "Lb_m",
            f"> |Lh_m + La_m - Lr_m| = {reach:g} (arms-horizontal pose reachable)",
            self.Lb_m,
        )
        _widen(self)


@dataclass(frozen=True)
class Masses:
    """Link masses in kg, each in [0, 100] (Codourey split: forearm pair 2/3 at the elbow, 1/3 on
    the platform). ``upper_arm_kg`` is one uniform upper arm, ``elbow_kg`` the elbow joint
    hardware, ``forearm_pair_kg`` the two rods of one limb, ``platform_kg`` and ``payload_kg`` at
    P. :class:`RobotParams` also requires that the drives can hold the robot at the home pose."""

    _RANGES: ClassVar[dict[str, tuple]] = {
        "upper_arm_kg": (0, 100),
        "elbow_kg": (0, 100),
        "forearm_pair_kg": (0, 100),
        "platform_kg": (0, 100),
        "payload_kg": (0, 100),
    }

    upper_arm_kg: float = 0.25
    elbow_kg: float = 0.03
    forearm_pair_kg: float = 0.08
    platform_kg: float = 0.15
    payload_kg: float = 0.0

    def __post_init__(self) -> None:
        _check_ranges(self, "masses")
        _widen(self)


@dataclass(frozen=True)
class Drive:
    """One joint drive: brushed DC motor in voltage mode behind a gearbox (same for all three).

    ``gear_ratio`` N > 0 (motor turns per joint turn); ``gear_efficiency`` η in (0, 1] scales the
    torque passed to the joint; ``torque_constant_nm_a`` k_t and ``back_emf_v_s_rad`` k_e > 0
    (motor side); ``resistance_ohm`` R > 0; ``rotor_inertia_kg_m2`` J_m > 0 (motor side, appears
    as N²·J_m at the joint); ``viscous_nm_s_rad`` >= 0 and ``coulomb_nm`` >= 0 act at the joint;
    ``coulomb_smoothing_rad_s`` ω_s > 0 is the speed scale of the smooth Coulomb law
    ``coulomb_nm·tanh(ω/ω_s)``; ``amplifier_gain_v_v`` > 0 maps the command (V) to the motor
    voltage; ``command_limit_v`` > 0 is the command clamp (± volts), at most the command word's
    full scale (``hdl.formats.COMMAND_FULL_SCALE_V``, 10 V). Upper bounds (``_RANGES``) are
    beyond any servo drive of this size and keep the integrator's arithmetic finite; the plant
    checks that its step resolves the stiffest mode these values make.
    """

    _RANGES: ClassVar[dict[str, tuple]] = {
        "gear_ratio": (0, 1000, "open"),
        "gear_efficiency": (0, 1, "open"),
        "torque_constant_nm_a": (0, 10, "open"),
        "back_emf_v_s_rad": (0, 10, "open"),
        "resistance_ohm": (0, 1000, "open"),
        "rotor_inertia_kg_m2": (0, 1, "open"),
        "viscous_nm_s_rad": (0, 100),
        "coulomb_nm": (0, 100),
        "coulomb_smoothing_rad_s": (0, 100, "open"),
        "amplifier_gain_v_v": (0, 100, "open"),
        "command_limit_v": (0, COMMAND_FULL_SCALE_V, "open"),
    }

    gear_ratio: float = 50.0
    gear_efficiency: float = 0.8
    torque_constant_nm_a: float = 0.05
    back_emf_v_s_rad: float = 0.05
    resistance_ohm: float = 2.5
    rotor_inertia_kg_m2: float = 1e-5
    viscous_nm_s_rad: float = 0.02
    coulomb_nm: float = 0.05
    coulomb_smoothing_rad_s: float = 1e-3
    amplifier_gain_v_v: float = 2.4
    command_limit_v: float = 10.0

    def __post_init__(self) -> None:
        _check_ranges(self, "drive")
        _widen(self)

    @property
    def torque_per_volt_nm_v(self) -> float:
        """Stall joint torque per command volt, η·N·k_t·k_amp/R (N·m/V)."""
        return (
            self.gear_efficiency
            * self.gear_ratio
            * self.torque_constant_nm_a
            * self.amplifier_gain_v_v
            / self.resistance_ohm
        )

    @property
    def damping_nm_s_rad(self) -> float:
        """Joint-side linear damping: back-EMF η·N²·k_t·k_e/R plus viscous (N·m·s/rad)."""
        return (
            self.gear_efficiency
            * self.gear_ratio**2
            * self.torque_constant_nm_a
            * self.back_emf_v_s_rad
            / self.resistance_ohm
            + self.viscous_nm_s_rad
        )


@dataclass(frozen=True)
class Encoder:
    """Incremental encoder on the motor shaft: ``lines_per_rev`` in 1..2**31, decoded
    ×``quadrature`` (1, 2 or 4) edges per line. :class:`RobotParams` also requires that one joint
    turn fits the FPGA's signed 32-bit position counter (``hdl.formats.POSITION_BITS``).

    Imperfections (all 0 = ideal; how they move the edges: :mod:`deltaservo.sim.encoder`):
    ``phase_error_deg`` B's departure from 90° behind A (electrical degrees), ``duty_error`` each
    channel's high time minus half a line period (fraction of the period), together leaving every
    quadrature state at least 10° wide: 90 − |phase_error_deg| − 360·|duty_error| >= 10 (so
    |phase_error_deg| <= 80, |duty_error| <= 2/9; a state of 0° would put an A and a B edge on top
    of each other); both need ``quadrature = 4``. ``once_per_rev_error_counts`` amplitude of the
    sinusoidal once-per-motor-revolution line position error (an eccentric disc; counts, |·| <=
    lines_per_rev·quadrature/(4π), where the line pitch varies by ±50 %).
    """

    lines_per_rev: int = 2000
    quadrature: int = 4
    phase_error_deg: float = 0.0
    duty_error: float = 0.0
    once_per_rev_error_counts: float = 0.0

    _RANGES: ClassVar[dict[str, tuple]] = {
        "lines_per_rev": (1, MAX_COUNTS_PER_REV),
        "quadrature": (1, 4),
        "phase_error_deg": (-90, 90),
        "duty_error": (-0.25, 0.25),
        "once_per_rev_error_counts": (-MAX_COUNTS_PER_REV, MAX_COUNTS_PER_REV),
    }

    def __post_init__(self) -> None:
        _check_ranges(self, "encoder")
        _require(self.quadrature in (1, 2, 4), "encoder", "quadrature", "1, 2 or 4", self.quadrature)
        state_deg = 90 - abs(self.phase_error_deg) - 360 * abs(self.duty_error)
        name = "duty_error" if self.duty_error else "phase_error_deg"
        _require(
            state_deg >= 10,
            "encoder",
            name,
            f"small enough to leave every quadrature state >= 10° wide "
            f"(90 - |phase_error_deg| - 360·|duty_error| = {state_deg:g})",
            getattr(self, name),
        )
        for name in ("phase_error_deg", "duty_error"):
            _require(
                getattr(self, name) == 0 or self.quadrature == 4,
                "encoder",
                name,
                "0 unless quadrature = 4",
                getattr(self, name),
            )
        most = self.lines_per_rev * self.quadrature / (4 * math.pi)
        _require(
            abs(self.once_per_rev_error_counts) <= most,
            "encoder",
            "once_per_rev_error_counts",
            f"within ±{most:g} (lines_per_rev·quadrature/4π)",
            self.once_per_rev_error_counts,
        )
        _widen(self)


@dataclass(frozen=True)
class Timing:
    """Rates in Hz: ``plant_rate_hz`` of the fixed-step physics (an integer multiple of
    ``control_rate_hz``, the servo sample rate). 10 kHz keeps the trajectory of a saturated
    -1 rad step within a small fraction of an encoder count (check in ``tests/test_plant.py``).
    Both at most :data:`MAX_PLANT_RATE_HZ`: a plant step shorter than the DAC's settling time
    (AD5754R, about 10 µs), which the time base does not model, would resolve nothing real.
    The plant also checks that its step resolves the drive's stiffest mode."""

    plant_rate_hz: int = 10_000
    control_rate_hz: int = 1_000

    _RANGES: ClassVar[dict[str, tuple]] = {
        "plant_rate_hz": (1, MAX_PLANT_RATE_HZ),
        "control_rate_hz": (1, MAX_PLANT_RATE_HZ),
    }

    def __post_init__(self) -> None:
        _check_ranges(self, "timing")
        _require(
            self.plant_rate_hz % self.control_rate_hz == 0,
            "timing",
            "plant_rate_hz",
            f"a positive multiple of control_rate_hz = {self.control_rate_hz}",
            self.plant_rate_hz,
        )

    @property
    def plant_steps_per_control(self) -> int:
        """Plant steps per control sample (10 by default)."""
        return self.plant_rate_hz // self.control_rate_hz


_TABLES = {"geometry": Geometry, "masses": Masses, "drive": Drive, "encoder": Encoder, "timing": Timing}


@dataclass(frozen=True)
class RobotParams:
    """Everything physical about the robot: its tables plus ``gravity_m_s2`` (in [0, 100], acting
    along -z of the base frame). Checks across tables: one joint turn fits the position counter
    (:data:`MAX_COUNTS_PER_REV`), and the drives hold the robot at the home pose."""

    geometry: Geometry = field(default_factory=Geometry)
    masses: Masses = field(default_factory=Masses)
    drive: Drive = field(default_factory=Drive)
    encoder: Encoder = field(default_factory=Encoder)
    timing: Timing = field(default_factory=Timing)
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        for name, cls in _TABLES.items():
            if not isinstance(getattr(self, name), cls):
                raise ParamsError(f"{name} must be a {cls.__name__}, not {getattr(self, name)!r}")
        value = require_number("gravity_m_s2", self.gravity_m_s2, 0, 100, error=ParamsError)
        object.__setattr__(self, "gravity_m_s2", value)
        if self.counts_per_rev > MAX_COUNTS_PER_REV:
            raise ParamsError(
                f"encoder.lines_per_rev = {self.encoder.lines_per_rev} gives "
                f"{self.counts_per_rev:.6g} counts per joint turn (x{self.encoder.quadrature} x gear_ratio "
                f"{self.drive.gear_ratio:g}), more than the {POSITION_BITS}-bit position counter holds "
                f"({MAX_COUNTS_PER_REV})"
            )
        self._check_holding()

    def _check_holding(self) -> None:
        """The drives must hold the robot still at the home pose (θ = 0) within the command limit:
        otherwise it falls at once and no experiment means anything."""
        from deltaservo.sim.dynamics import gravity_torque_nm  # dynamics imports this module

        need_nm = float(max(abs(gravity_torque_nm(self, (0.0, 0.0, 0.0)))))
        have_nm = self.drive.torque_per_volt_nm_v * self.drive.command_limit_v
        if need_nm > have_nm:
            raise ParamsError(
                f"masses and drive: holding the robot at the home pose needs {need_nm:.3g} N·m per joint, "
                f"more than the drives give at drive.command_limit_v = {self.drive.command_limit_v:g} V "
                f"({have_nm:.3g} N·m = gear_efficiency·gear_ratio·torque_constant_nm_a·amplifier_gain_v_v"
                f"·command_limit_v/resistance_ohm); lighten the masses (payload_kg = "
                f"{self.masses.payload_kg:g}) or strengthen the drive"
            )

    @property
    def counts_per_rev(self) -> float:
        """Encoder counts per joint revolution, lines·quadrature·N (400 000 by default)."""
        return self.encoder.lines_per_rev * self.encoder.quadrature * self.drive.gear_ratio

    @property
    def counts_per_rad(self) -> float:
        """Encoder counts per joint radian (about 63 662 by default)."""
        return self.counts_per_rev / (2.0 * math.pi)

    @property
    def plant_step_s(self) -> float:
        """Fixed step of the plant integrator, 1/plant_rate_hz (s)."""
        return 1.0 / self.timing.plant_rate_hz

    @property
    def control_period_s(self) -> float:
        """Servo sample period h, 1/control_rate_hz (s)."""
        return 1.0 / self.timing.control_rate_hz

    def with_overrides(self, tables: dict[str, Any]) -> RobotParams:
        """A copy with values replaced, e.g. ``{"masses": {"payload_kg": 0.5}}``.

        ``tables`` maps table names to dicts of keys, plus an optional top-level
        ``gravity_m_s2``. An unknown table or key raises :class:`ParamsError`.
        """
        if not isinstance(tables, dict):
            raise ParamsError(f"overrides must be a table of tables, not {tables!r}")
        changes: dict[str, Any] = {}
        for name, values in tables.items():
            if name == "gravity_m_s2":
                changes[name] = values
                continue
            if name not in _TABLES:
                known = ", ".join(sorted(_TABLES) + ["gravity_m_s2"])
                raise ParamsError(f"unknown parameter table {name!r} (known: {known})")
            if not isinstance(values, dict):
                raise ParamsError(f"{name} must be a table, not {values!r}")
            cls = _TABLES[name]
            keys = {f.name for f in dataclasses.fields(cls)}
            for key in values:
                if key not in keys:
                    raise ParamsError(f"unknown key {name}.{key} (known: {', '.join(sorted(keys))})")
            changes[name] = dataclasses.replace(getattr(self, name), **values)
        return dataclasses.replace(self, **changes)


def load_params(path: str | Path) -> RobotParams:
    """Read a TOML file whose tables ``[geometry] [masses] [drive] [encoder] [timing]`` (and a
    top-level ``gravity_m_s2``) override the defaults; every key is optional.

    Raises :class:`ParamsError` for a missing or unreadable file, bad TOML, an unknown table or
    key, a wrong type or an out-of-range value.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")  # a byte-order mark is allowed; CRLF is TOML
    except OSError as exc:
        raise ParamsError(f"params file '{path}' cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ParamsError(f"params file '{path}' is not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"params file '{path}' is not valid TOML: {exc}") from None
    try:
        return RobotParams().with_overrides(data)
    except ParamsError as exc:
        raise ParamsError(f"params file '{path}': {exc}") from None
