"""The project file: one TOML holding the robot, the FPGA build and the controller designs.

A project file is a robot file (:mod:`deltaservo.sim.params`: ``[geometry] [masses] [drive]
[encoder] [timing]``, ``gravity_m_s2``; the sample rate is ``timing.control_rate_hz``) with two
more tables, every key optional:

* ``[build]`` the FPGA build every command uses (:class:`Build`: axes, clock, outputs, PWM
  frequency, host bus): ``hdl generate`` writes its Verilog, ``export-coeffs`` its register
  header, ``experiment --backend model`` and ``cosim`` simulate it;
* ``[design]`` the controller designs (:class:`Design`: MDDS c1 and b̄ margin, the tuned PID's
  bandwidth, optionally an identified joint model a, b replacing the linearised one).

:func:`load_project` reads one (unknown tables and keys refused; one-line :class:`ParamsError`
naming the key as written). A :class:`Project` *is* a :class:`~deltaservo.sim.params.RobotParams`
(a subclass), so every function taking the robot takes the project, and the two readers below are
how the rest of the code sees it: :func:`build_of` (the FPGA build) and :func:`design_of` (the
design constants); on a plain ``RobotParams`` they return the defaults (:data:`LIBRARY_BUILD` for
the bit-true loops, the library's build from before the project file).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from deltaservo.common.numbers import require_int, require_number
from deltaservo.hdl.regmap import (
    DEFAULT_CLK_HZ,
    DEFAULT_PWM_FREQUENCY_HZ,
    MAX_AXES,
    MIN_PWM_TOP_CYCLES,
    OUTPUT_KINDS,
    RegisterMap,
    build_register_map,
)
from deltaservo.sim.params import _TABLES, ParamsError, RobotParams, load_params

__all__ = [
    "Build",
    "Design",
    "Project",
    "LIBRARY_BUILD",
    "PROJECT_TABLES",
    "load_project",
    "build_of",
    "check_closed_loop_build",
    "design_of",
    "default_pid_bandwidth",
    "project_from_args",
    "project_from_data",
    "add_project_option",
    "as_tables",
    "changed_values",
    "project_record",
    "register_exports",
]

#: the bus kinds of hdl/top.py (not imported: it pulls in Amaranth)
BUS_KINDS = ("wishbone", "spi")


def default_pid_bandwidth() -> float:
    """The tuned PID's default bandwidth, read from ``dsp.pid.tuned_params`` (its one home)."""
    from deltaservo.dsp import pid

    return float(inspect.signature(pid.tuned_params).parameters["bandwidth_rad_s"].default)


def _default_c1() -> float:
    from deltaservo.sim.controllers import MDDS_C1_1_S

    return float(MDDS_C1_1_S)


@dataclass(frozen=True)
class Build:
    """One FPGA build (what ``hdl generate --axes --clk-hz --output --pwm-hz --bus`` takes).

    ``axes`` 1..:data:`~deltaservo.hdl.regmap.MAX_AXES`; ``clk_hz`` the sync clock, 1 MHz .. 2**32 - 1
    (the 32-bit CLK_HZ register); ``output`` dac, pwm or both; ``pwm_hz`` the reset PWM
    frequency (the 16-bit PWM counter with at least 8-bit duty resolution at ``clk_hz``);
    ``bus`` wishbone or spi. The strobe rate is the robot's ``timing.control_rate_hz``.
    """

    axes: int = 3
    clk_hz: int = DEFAULT_CLK_HZ
    output: str = "both"
    pwm_hz: float = DEFAULT_PWM_FREQUENCY_HZ
    bus: str = "wishbone"

    def __post_init__(self) -> None:
        require_int("build.axes", self.axes, 1, MAX_AXES, error=ParamsError)
        require_int("build.clk_hz", self.clk_hz, 1_000_000, (1 << 32) - 1, error=ParamsError)
        for name, kinds in (("output", OUTPUT_KINDS), ("bus", BUS_KINDS)):
            if getattr(self, name) not in kinds:
                raise ParamsError(
                    f"build.{name} must be one of {', '.join(kinds)}, not {getattr(self, name)!r}"
                )
        lo, hi = self.clk_hz / (2 * ((1 << 16) - 1)), self.clk_hz / (2 * MIN_PWM_TOP_CYCLES)
        require_number("build.pwm_hz", self.pwm_hz, lo, hi, error=ParamsError)  # kept as written:
        # an int stays an int, so the co-simulation's build cache keeps its folder names

    def check_sample_rate(self, sample_rate_hz: float) -> None:
        """The strobe counter (32 bits) holds 2 .. 2**32 - 1 cycles per sample."""
        require_number(
            "timing.control_rate_hz",
            sample_rate_hz,
            self.clk_hz / ((1 << 32) - 1),
            self.clk_hz / 2,
            error=ParamsError,
        )

    def core_params(self, sample_rate_hz: float) -> dict[str, Any]:
        """Keyword arguments of ``hdl.generate.render`` for this build."""
        return {
            "n_axes": self.axes,
            "clk_hz": self.clk_hz,
            "output": self.output,
            "sample_rate_hz": float(sample_rate_hz),
            "pwm_frequency_hz": self.pwm_hz,
            "bus": self.bus,
        }

    def register_map(self, sample_rate_hz: float) -> RegisterMap:
        """This build's register map (hdl/regmap.py, the map's one home)."""
        return build_register_map(
            self.axes,
            self.clk_hz,
            self.output,
            sample_rate_hz=float(sample_rate_hz),
            pwm_frequency_hz=self.pwm_hz,
        )


#: the build of the bit-true loops for a plain RobotParams (library callers, the tests): the one
#: they simulated before the project file, 3 axes at 50 MHz with the DAC only
LIBRARY_BUILD = Build(output="dac")


@dataclass(frozen=True)
class Design:
    """The controller design constants (``[design]``).

    ``c1_1_s`` MDDS (and TDC) manifold slope c1 in 1/s, in (0, control rate) (the discrete
    manifold needs c1·h < 1; default the paper's 20); ``b_bar_margin`` |b̄|/b of MDDS and TDC in
    [1, 100] (absent: the controllers' own default, ``sim.controllers``); ``pid_bandwidth_rad_s``
    the tuned PID's closed-loop pole ω in (0, 10000] rad/s, ADRC's and CTC's too (absent: that of
    ``dsp.pid.tuned_params``, :func:`default_pid_bandwidth`); ``a_1_s`` and ``b_rad_s2_v`` an
    identified first-order joint model b/(s(s+a)) (``identify --write`` writes them): one number
    for every joint or a list of one per joint, a in [0, 10000] 1/s, b in (0, 1e6] rad/(s²·V);
    absent, the controllers are designed on the linearised model at the experiment's start pose.
    """

    _OPTIONAL: ClassVar[tuple[str, ...]] = ("b_bar_margin", "pid_bandwidth_rad_s", "a_1_s", "b_rad_s2_v")

    c1_1_s: float = field(default_factory=_default_c1)
    b_bar_margin: float | None = None
    pid_bandwidth_rad_s: float | None = None
    a_1_s: float | tuple[float, ...] | None = None
    b_rad_s2_v: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "c1_1_s", require_number("design.c1_1_s", self.c1_1_s, 0, lo_open=True, error=ParamsError))
        if self.b_bar_margin is not None:
            set_(
                self,
                "b_bar_margin",
                float(require_number("design.b_bar_margin", self.b_bar_margin, 1, 100, error=ParamsError)),
            )
        if self.pid_bandwidth_rad_s is not None:
            w = require_number(
                "design.pid_bandwidth_rad_s",
                self.pid_bandwidth_rad_s,
                0,
                1e4,
                lo_open=True,
                error=ParamsError,
            )
            set_(self, "pid_bandwidth_rad_s", float(w))
        for name, lo, hi, lo_open in (("a_1_s", 0, 1e4, False), ("b_rad_s2_v", 0, 1e6, True)):
            v = getattr(self, name)
            if v is None:
                continue
            if isinstance(v, (list, tuple)):
                if len(v) != 3:
                    raise ParamsError(
                        f"design.{name} must be one number or a list of 3 (one per joint), not {list(v)!r}"
                    )
                vals = tuple(
                    float(
                        require_number(f"design.{name}[{j}]", x, lo, hi, lo_open=lo_open, error=ParamsError)
                    )
                    for j, x in enumerate(v)
                )
                set_(self, name, vals)
            else:
                set_(
                    self,
                    name,
                    float(require_number(f"design.{name}", v, lo, hi, lo_open=lo_open, error=ParamsError)),
                )
        if (self.a_1_s is None) != (self.b_rad_s2_v is None):
            raise ParamsError("design.a_1_s and design.b_rad_s2_v go together: give both or neither")

    def per_joint(self, name: str) -> tuple[float, float, float] | None:
        """``a_1_s`` or ``b_rad_s2_v`` as one value per joint (None if absent)."""
        v = getattr(self, name)
        if v is None:
            return None
        return tuple(v) if isinstance(v, tuple) else (v, v, v)  # type: ignore[return-value]

    def model(self, params: RobotParams, theta0_rad) -> tuple[Any, Any]:
        """The design model (a [1/s], b [rad/(s²·V)]) per joint: the identified one if given,
        else the linearised joint at ``theta0_rad``."""
        import numpy as np

        if self.a_1_s is not None:
            return np.array(self.per_joint("a_1_s")), np.array(self.per_joint("b_rad_s2_v"))
        from deltaservo.sim.dynamics import joint_first_order_model

        return joint_first_order_model(params, theta0_rad)


@dataclass(frozen=True)
class Project(RobotParams):
    """The robot (the fields of :class:`RobotParams`) plus its FPGA ``build`` and controller
    ``design``; ``source`` is the file it was read from (None: the defaults). Checks across
    tables: the build's strobe counter holds the sample period, c1·h < 1."""

    build: Build = field(default_factory=Build)
    design: Design = field(default_factory=Design)
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, cls in (("build", Build), ("design", Design)):
            if not isinstance(getattr(self, name), cls):
                raise ParamsError(f"{name} must be a {cls.__name__}, not {getattr(self, name)!r}")
        self.build.check_sample_rate(self.timing.control_rate_hz)
        rate = self.timing.control_rate_hz
        if not self.design.c1_1_s < rate:
            raise ParamsError(
                f"design.c1_1_s must be < timing.control_rate_hz = {rate} (c1·h < 1), "
                f"not {self.design.c1_1_s!r}"
            )

    @classmethod
    def of(cls, robot: RobotParams, **kw: Any) -> Project:
        """A project of ``robot`` with the default build and design unless given in ``kw``."""
        fields = {f.name: getattr(robot, f.name) for f in dataclasses.fields(RobotParams)}
        return cls(**fields, **kw)


def check_closed_loop_build(build: Build) -> None:
    """What the bit-true loops (model backend, co-simulation) need of a build, one-line
    ParamsError naming the key: one axis per joint of the delta (3) and the Wishbone bus. The
    plant's voltage comes from the DAC (dac, both) or, PWM-only, from the bridge's mean voltage
    (sim/pwm_drive.py)."""
    if build.axes != 3:
        raise ParamsError(
            f"build.axes must be 3 for the closed loop (one per joint of the delta robot), not {build.axes} "
            "(hdl generate and export-coeffs take any axis count)"
        )
    if build.bus != "wishbone":
        raise ParamsError(f"build.bus must be wishbone for the closed loop, not {build.bus!r}")


def register_exports(params: RobotParams, fmt: str) -> dict[str, str]:
    """The register map of ``params``' build as ``export-coeffs`` writes it beside the
    coefficients: ``deltaservo_regs.h`` (``fmt`` "c") or ``regmap.json`` (the same text as
    ``hdl generate``'s, from hdl/export.py)."""
    from deltaservo.hdl import export

    build = build_of(params) if isinstance(params, Project) else Build()
    rm = build.register_map(params.timing.control_rate_hz)
    if fmt == "c":
        return {"deltaservo_regs.h": export.c_header(rm, build.bus)}
    return {"regmap.json": export.json_map(rm, build.bus)}


#: the tables a project file adds to a robot file
PROJECT_TABLES = {"build": Build, "design": Design}


def build_of(params: RobotParams) -> Build:
    """The FPGA build of ``params``: a project's, else :data:`LIBRARY_BUILD`."""
    return params.build if isinstance(params, Project) else LIBRARY_BUILD


def design_of(params: RobotParams) -> Design:
    """The controller design constants of ``params``: a project's, else the defaults."""
    return params.design if isinstance(params, Project) else _default_design()


@functools.cache
def _default_design() -> Design:
    return Design()  # built on first use: its defaults import sim.controllers, which imports this


def _table(cls: type, name: str, values: Any) -> Any:
    if not isinstance(values, dict):
        raise ParamsError(f"{name} must be a table, not {values!r}")
    keys = {f.name for f in dataclasses.fields(cls)}
    for key in values:
        if key not in keys:
            raise ParamsError(f"unknown key {name}.{key} (known: {', '.join(sorted(keys))})")
    return cls(**values)


def project_from_data(data: dict[str, Any], source: str | None = None) -> Project:
    """The project of a parsed TOML document (a robot file's tables plus ``[build]``, ``[design]``)."""
    known = sorted([*_TABLES, "gravity_m_s2", *PROJECT_TABLES])
    for name in data:
        if name not in known:
            raise ParamsError(f"unknown table {name!r} (known: {', '.join(known)})")
    robot = RobotParams().with_overrides({k: v for k, v in data.items() if k not in PROJECT_TABLES})
    extra = {name: _table(cls, name, data.get(name, {})) for name, cls in PROJECT_TABLES.items()}
    return Project.of(robot, **extra, source=source)


def load_project(path: str | Path) -> Project:
    """Read a project file (a robot file is one too: its build and design are the defaults).

    Raises :class:`ParamsError` (one line naming the file and the key) for a missing or
    unreadable file, bad TOML, an unknown table or key, a wrong type or an out-of-range value.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise ParamsError(f"project file '{path}' cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ParamsError(f"project file '{path}' is not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamsError(f"project file '{path}' is not valid TOML: {exc}") from None
    try:
        return project_from_data(data, source=str(path))
    except ParamsError as exc:
        raise ParamsError(f"project file '{path}': {exc}") from None


def add_project_option(parser: Any) -> None:
    """``--project FILE`` (beside the command's ``--config``)."""
    parser.add_argument(
        "--project",
        metavar="FILE",
        help="project file: robot, FPGA build, controller design (TOML; deltaservo init writes one, "
        "see docs/howto.md); not together with --config",
    )


def project_from_args(args: Any) -> Project:
    """The project of a command's ``--project`` / ``--config`` (neither: the defaults; both:
    refused, a ValueError naming them). ``--config`` reads a robot file (robot tables only)."""
    project, config = getattr(args, "project", None), getattr(args, "config", None)
    if project and config:
        raise ValueError(
            "give --project or --config, not both (a project file holds the robot tables of a --config file)"
        )
    if project:
        return load_project(project)
    if config:
        return Project.of(load_params(config), source=str(config))
    return Project()


def as_tables(p: RobotParams) -> dict[str, Any]:
    """Every value of ``p`` as TOML-like tables (a plain RobotParams: the default build and design;
    absent optional design keys left out), JSON-ready."""
    out: dict[str, Any] = {"gravity_m_s2": p.gravity_m_s2}
    for name in _TABLES:
        out[name] = dataclasses.asdict(getattr(p, name))
    out["build"] = dataclasses.asdict(build_of(p) if isinstance(p, Project) else Build())
    design = dataclasses.asdict(design_of(p))
    out["design"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in design.items() if v is not None}
    return out


def changed_values(p: RobotParams) -> list[tuple[str, Any, Any]]:
    """``(table.key, value, default)`` for every value of ``p`` that differs from the defaults."""
    have, default = as_tables(p), as_tables(Project())
    out = []
    for name, values in have.items():
        if not isinstance(values, dict):
            if values != default[name]:
                out.append((name, values, default[name]))
            continue
        for key, v in values.items():
            d = default[name].get(key)
            if v != d:
                out.append((f"{name}.{key}", v, d))
    return out


def project_record(p: RobotParams) -> dict[str, Any]:
    """What a summary records of the project: its file, every value and their SHA-256 (of the
    values as sorted JSON: equal projects, equal hashes, whatever the file's layout)."""
    values = as_tables(p)
    digest = hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()
    source = p.source if isinstance(p, Project) else None
    return {"file": source, "sha256": digest, "values": values}
