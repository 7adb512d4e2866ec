"""The study spec (TOML): what to run, over which robot variants. Everything is checked here,
before any variant runs; a bad entry is one :class:`SpecError` line naming it as written.

```toml
[study]
experiment = "trajectory"          # a name of sim.experiments.EXPERIMENTS
controllers = ["mdds", "adrc"]     # names of sim.controllers.CONTROLLERS
backend = "float"                  # float | model
velocity = ["backdiff"]            # optional estimator axis (dsp.measure.ESTIMATORS)
samples = 0                        # 0: the full grid; N: N seeded random draws from the ranges
seed = 1                           # the draws' seed
duration_s = 0.5                   # optional: shorten the experiment (default: its own)
params = "robot.toml"              # optional nominal robot (relative to the spec), default robot
[vary]                             # robot parameters by their TOML path
"masses.payload_kg" = [0.0, 0.5]                       # a list of values
"drive.torque_constant_nm_a" = {min = 0.035, max = 0.065, n = 3}   # a range (n: grid points)
```

Every value is checked by :mod:`deltaservo.sim.params` on the nominal robot, alone; a
combination the robot refuses (e.g. a payload too heavy for a weak motor) is a failed variant,
reported in its row.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from deltaservo.sim.params import ParamsError, RobotParams, load_params

__all__ = ["SpecError", "StudySpec", "Variant", "load_spec", "parse_spec"]

BACKENDS = ("float", "model")
_STUDY_KEYS = {"experiment", "controllers", "backend", "velocity", "samples", "seed", "duration_s", "params"}
_RANGE_KEYS = {"min", "max", "n"}
#: most variants a spec may ask for (a typo in a grid should not start a week of work)
MAX_VARIANTS = 100_000


class SpecError(ValueError):
    """A bad study spec (one line naming the key as written)."""


@dataclass(frozen=True)
class Variant:
    """One robot of the study: ``values`` (TOML path -> value) over the nominal robot; ``index``
    its position in the study (0-based)."""

    index: int
    values: tuple[tuple[str, Any], ...]

    @property
    def key(self) -> str:
        """A stable name of the values alone (12 hex digits)."""
        text = json.dumps(self.values, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def overrides(self) -> dict[str, Any]:
        """The values as :meth:`RobotParams.with_overrides` tables."""
        return _tables(dict(self.values))


@dataclass(frozen=True)
class StudySpec:
    """A checked spec: see the module docstring. ``axes``: path -> values of the grid (lists, or
    the grid points of a range); ``ranges``: path -> (min, max) of the ranges (drawn from when
    ``samples`` > 0); ``nominal``: the robot the controllers are designed on."""

    experiment: str
    controllers: tuple[str, ...]
    backend: str
    velocity: tuple[str, ...]
    samples: int
    seed: int
    duration_s: float | None
    nominal: RobotParams
    axes: dict[str, tuple[Any, ...]]
    ranges: dict[str, tuple[float, float]]

    def variants(self) -> list[Variant]:
        """The full grid (``samples`` = 0) or ``samples`` seeded draws: a list value drawn
        uniformly from the list, a range uniformly in [min, max] (integers for int
        parameters)."""
        paths = list(self.axes)
        if self.samples == 0:
            combos = itertools.product(*(self.axes[p] for p in paths))
            return [Variant(i, tuple(zip(paths, c))) for i, c in enumerate(combos)]
        rng = np.random.default_rng(self.seed)
        out = []
        for i in range(self.samples):
            vals = []
            for p in paths:
                if p in self.ranges:
                    lo, hi = self.ranges[p]
                    v: Any = (
                        int(rng.integers(int(lo), int(hi) + 1))
                        if _is_int_param(p)
                        else float(rng.uniform(lo, hi))
                    )
                else:
                    v = self.axes[p][int(rng.integers(len(self.axes[p])))]
                vals.append((p, v))
            out.append(Variant(i, tuple(vals)))
        return out


def _tables(values: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for path, v in values.items():
        if "." in path:
            table, key = path.split(".", 1)
            out.setdefault(table, {})[key] = v
        else:
            out[path] = v
    return out


def _field_type(path: str) -> str | None:
    """The declared type ("int" or "float") of a parameter path, None if there is no such path."""
    nominal = RobotParams()
    if path == "gravity_m_s2":
        return "float"
    if path.count(".") != 1:
        return None
    table, key = path.split(".")
    obj = getattr(nominal, table, None)
    if obj is None or not dataclasses.is_dataclass(obj) or table.startswith("_"):
        return None
    for f in dataclasses.fields(obj):
        if f.name == key:
            return str(f.type)
    return None


def _is_int_param(path: str) -> bool:
    return _field_type(path) == "int"


def _check_value(nominal: RobotParams, path: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"vary.{path}: values must be numbers, not {value!r}")
    try:
        nominal.with_overrides(_tables({path: value}))
    except ParamsError as exc:
        raise SpecError(f"vary.{path} = {value!r}: {exc}") from None


def _axis(nominal: RobotParams, path: str, raw: Any) -> tuple[tuple[Any, ...], tuple[float, float] | None]:
    if _field_type(path) is None:
        raise SpecError(f"vary: no robot parameter {path!r} (write it as table.key, e.g. masses.payload_kg)")
    if isinstance(raw, list):
        if not raw:
            raise SpecError(f"vary.{path} is an empty list")
        for v in raw:
            _check_value(nominal, path, v)
        if len(set(raw)) != len(raw):
            raise SpecError(f"vary.{path} lists a value twice")
        return tuple(raw), None
    if isinstance(raw, dict):
        unknown = set(raw) - _RANGE_KEYS
        if unknown:
            raise SpecError(f"vary.{path}: unknown key {sorted(unknown)[0]!r} (a range has min, max, n)")
        if "min" not in raw or "max" not in raw:
            raise SpecError(f"vary.{path}: a range needs min and max")
        lo, hi = raw["min"], raw["max"]
        _check_value(nominal, path, lo)
        _check_value(nominal, path, hi)
        if lo > hi:
            raise SpecError(f"vary.{path}: min = {lo!r} is above max = {hi!r}")
        n = raw.get("n", 3)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SpecError(f"vary.{path}.n must be an integer >= 1, not {n!r}")
        pts = np.linspace(lo, hi, n) if n > 1 else np.array([lo])
        grid = sorted({int(round(v)) for v in pts}) if _is_int_param(path) else [float(v) for v in pts]
        return tuple(dict.fromkeys(grid)), (float(lo), float(hi))
    raise SpecError(f"vary.{path} must be a list of values or a range {{min, max}}, not {raw!r}")


def _names(study: dict[str, Any], key: str, choices, default: tuple[str, ...] | None) -> tuple[str, ...]:
    raw = study.get(key)
    if raw is None:
        if default is None:
            raise SpecError(f"study.{key} is missing")
        return default
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise SpecError(f"study.{key} must be a non-empty list of names, not {raw!r}")
    for n in raw:
        if n not in choices:
            raise SpecError(f"study.{key}: unknown name {n!r}; choose from {', '.join(choices)}")
    if len(set(raw)) != len(raw):
        raise SpecError(f"study.{key} names a value twice")
    return tuple(raw)


def parse_spec(data: dict[str, Any], base: Path = Path()) -> StudySpec:
    """Check a spec's TOML tables (``base``: the folder that ``params`` is relative to)."""
    from deltaservo.dsp.measure import ESTIMATORS
    from deltaservo.sim.controllers import CONTROLLERS
    from deltaservo.sim.experiments import EXPERIMENTS

    for table in data:
        if table not in ("study", "vary"):
            raise SpecError(f"unknown table [{table}] (a spec has [study] and [vary])")
    study = data.get("study")
    if not isinstance(study, dict):
        raise SpecError("the spec has no [study] table")
    for key in study:
        if key not in _STUDY_KEYS:
            raise SpecError(f"unknown key study.{key} (known: {', '.join(sorted(_STUDY_KEYS))})")
    exp = study.get("experiment")
    if exp not in EXPERIMENTS:
        raise SpecError(f"study.experiment must be one of {', '.join(EXPERIMENTS)}, not {exp!r}")
    controllers = _names(study, "controllers", list(CONTROLLERS), None)
    backend = study.get("backend", "float")
    if backend not in BACKENDS:
        raise SpecError(f"study.backend must be one of {', '.join(BACKENDS)}, not {backend!r}")
    velocity = _names(study, "velocity", list(ESTIMATORS), ("backdiff",))
    samples, seed = study.get("samples", 0), study.get("seed", 1)
    for key, v in (("samples", samples), ("seed", seed)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise SpecError(f"study.{key} must be an integer >= 0, not {v!r}")
    duration = study.get("duration_s")
    if duration is not None and (
        isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0 < duration <= 60
    ):
        raise SpecError(f"study.duration_s must be a number in (0, 60], not {duration!r}")
    nominal = RobotParams()
    if "params" in study:
        if not isinstance(study["params"], str):
            raise SpecError(f"study.params must be a file name, not {study['params']!r}")
        try:
            nominal = load_params(base / study["params"])
        except ParamsError as exc:
            raise SpecError(f"study.params: {exc}") from None
    vary = data.get("vary", {})
    if not isinstance(vary, dict):
        raise SpecError("[vary] must be a table of parameter paths")
    axes, ranges = {}, {}
    for path, raw in _flatten(vary):
        axes[path], rng = _axis(nominal, path, raw)
        if rng is not None:
            ranges[path] = rng
    n = samples or int(np.prod([len(v) for v in axes.values()])) if axes else 1
    if n > MAX_VARIANTS:
        raise SpecError(f"the spec asks for {n} variants, more than {MAX_VARIANTS}")
    return StudySpec(
        exp,
        controllers,
        backend,
        velocity,
        samples,
        seed,
        None if duration is None else float(duration),
        nominal,
        axes,
        ranges,
    )


def _flatten(vary: dict[str, Any]):
    """(path, value) of [vary]: quoted paths ("masses.payload_kg" = ...) or sub-tables
    ([vary.masses] payload_kg = ...), the latter told from a range by its keys."""
    for k, v in vary.items():
        if isinstance(v, dict) and not (set(v) & _RANGE_KEYS):
            for k2, v2 in v.items():
                yield f"{k}.{k2}", v2
        else:
            yield k, v


def load_spec(path: str | os.PathLike[str]) -> StudySpec:
    """Read and check a spec file (:class:`SpecError` naming the file for an unreadable one)."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise SpecError(f"spec file '{path}' cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise SpecError(f"spec file '{path}' is not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"spec file '{path}' is not valid TOML: {exc}") from None
    return parse_spec(data, path.parent)
