"""Software in the loop (``--backend sil``): the generated C firmware, compiled for the host, runs
the estimators and the laws in place of their Python steps.

Everything else is the model backend's (:func:`deltaservo.sim.model_loop.run_model_with`): the
firmware model's interrupt sequence and bus timing, the FPGA model, the plant, the schedule. The C
is generated from the run's own axes (:func:`deltaservo.firmware_model.firmware_c.generate`),
compiled with the host's ``cc`` as a shared library (the flags of the export check: C99,
``-Wall -Wextra -Werror -pedantic -Wconversion``) and called through :mod:`ctypes`: per axis and
strobe one ``ds_estimate`` and one ``ds_law`` call on a ``ds_firmware_t`` the library's code
owns. The Python objects left on the axes only forward to it, so a command that differs from the
model backend's is the C's.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import pathlib
import shutil
import subprocess
import tempfile
from typing import Any

from deltaservo.dsp.measure import QMeasurement
from deltaservo.firmware_model import firmware_c
from deltaservo.hdl import export
from deltaservo.sim.controllers import DEFAULT_ESTIMATOR

__all__ = ["SilError", "CFLAGS", "check_tools", "compile_library", "SilFirmware", "install", "run_sil"]

#: host compile flags: the same warnings the export promises, as errors
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-fPIC", "-shared")

#: the integrator's three functions, for a library only SIL calls (the interrupt body is unused)
_STUBS = """/* SIL stubs: the control interrupt is not run on the host (the firmware model runs it) */
#include "deltaservo_control.h"
uint32_t ds_read(uint32_t addr) { (void)addr; return 0u; }
void ds_write(uint32_t addr, uint32_t value) { (void)addr; (void)value; }
void ds_reference(uint32_t strobe, uint32_t axis, ds_ref_t *ref) {
    (void)strobe; (void)axis; ref->position = 0; ref->velocity = 0; ref->acceleration = 0;
}
"""


class SilError(OSError):
    """The host compiler is missing or refused the generated C (first line of its message)."""


class _Meas(ctypes.Structure):
    _fields_ = [("position", ctypes.c_int64), ("velocity", ctypes.c_int64)]


class _Ref(ctypes.Structure):
    _fields_ = [("position", ctypes.c_int64), ("velocity", ctypes.c_int32), ("acceleration", ctypes.c_int32)]


def _cache_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("DELTASERVO_SIL_CACHE", tempfile.gettempdir())) / "deltaservo-sil"


def check_tools(cc: str | None = None) -> None:
    """:class:`SilError` naming what to install unless the host C compiler is on the PATH."""
    cc = cc or os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise SilError(f"C compiler {cc!r} not found: install gcc (apt-get install gcc) or set CC")


def compile_library(files: dict[str, str], cc: str | None = None, stubs: str = _STUBS) -> pathlib.Path:
    """Compile ``files`` (name -> C text: the control source and its headers) with ``stubs`` (the
    integrator's functions; default: inert SIL stubs) into a shared library; returns its path.
    Cached by the sources' hash (same text, same library)."""
    cc = cc or os.environ.get("CC", "cc")
    check_tools(cc)
    text = "\0".join(f"{k}\0{v}" for k, v in sorted({**files, "stubs": stubs}.items()))
    digest = hashlib.sha256((text + " ".join((cc, *CFLAGS))).encode()).hexdigest()[:16]
    folder = _cache_dir() / digest
    lib = folder / "libdeltaservo_sil.so"
    if lib.exists():
        return lib
    work = pathlib.Path(tempfile.mkdtemp(prefix="sil-", dir=_cache_dir().parent))
    try:
        for name, text in {**files, "sil_stubs.c": stubs}.items():
            (work / name).write_text(text)
        cmd = [cc, *CFLAGS, "-o", str(work / lib.name), firmware_c.SOURCE, "sil_stubs.c"]
        proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["(no message)"])[0]
            raise SilError(f"{cc} refused the generated C: {first}")
        folder.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(OSError):  # another process cached the same sources first
            work.rename(folder)
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
    return lib


class SilFirmware:
    """The compiled firmware of a set of axes: one ``ds_firmware_t`` in the library's memory.

    ``estimate(axis, words) -> QMeasurement`` and ``law(axis, meas, ref) -> command`` call the C
    steps; the states live in the C struct (reset by ``ds_init`` with ``home_counts``)."""

    def __init__(self, library: pathlib.Path, home_counts: list[int]):
        self.lib = ctypes.CDLL(str(library))
        lib = self.lib
        lib.ds_firmware_size.restype = ctypes.c_uint32
        lib.ds_estimate.argtypes = [
            ctypes.c_void_p,
            ctypes.c_uint32,
            ctypes.POINTER(ctypes.c_int64),
            ctypes.POINTER(_Meas),
        ]
        lib.ds_estimate.restype = None
        lib.ds_law.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.POINTER(_Meas), ctypes.POINTER(_Ref)]
        lib.ds_law.restype = ctypes.c_int32
        lib.ds_init.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int32)]
        self.fw = ctypes.create_string_buffer(lib.ds_firmware_size())
        n = len(home_counts)
        lib.ds_init(self.fw, (ctypes.c_int32 * n)(*home_counts))
        self._meas, self._ref = _Meas(), _Ref()
        self._words = (ctypes.c_int64 * 8)()

    def estimate(self, axis: int, words: tuple[int, ...]) -> QMeasurement:
        w = self._words
        for i, v in enumerate(words):
            w[i] = v
        self.lib.ds_estimate(self.fw, axis, w, ctypes.byref(self._meas))
        return QMeasurement(self._meas.position, self._meas.velocity)

    def law(self, axis: int, meas: QMeasurement, ref: Any) -> int:
        m, r = self._meas, self._ref
        m.position, m.velocity = meas
        r.position, r.velocity, r.acceleration = ref
        return int(self.lib.ds_law(self.fw, axis, ctypes.byref(m), ctypes.byref(r)))


class _Forward:
    """Forwards every attribute to the Python object it replaces (names, formats, cycle costs,
    the host-side reference quantisation); only the step runs in C."""

    def __init__(self, inner: Any, fw: Any, axis: int):
        self._inner, self._fw, self._axis = inner, fw, axis

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def instrumented(self, *args: Any, **kwargs: Any) -> Any:
        raise SilError("the SIL backend runs the compiled C: it has no instrumented steps")


class CompiledEstimator(_Forward):
    """An estimator whose step runs in compiled firmware (``fw.estimate``: SIL or PIL)."""

    def step(self, state: Any, *words: int) -> tuple[Any, QMeasurement]:
        return state, self._fw.estimate(self._axis, words)


class CompiledLaw(_Forward):
    """A law whose step runs in compiled firmware (``fw.law``: SIL or PIL)."""

    def step(self, state: Any, meas: QMeasurement, ref: Any) -> tuple[Any, int]:
        return state, self._fw.law(self._axis, meas, ref)


def firmware_files(loop: Any, generator: Any = None) -> dict[str, str]:
    """The generated firmware of a built :class:`~deltaservo.sim.bittrue.BitTrueLoop` (its axes,
    register map and the settings its firmware model writes), with the register header."""
    fw, tb = loop.firmware, loop.timebase
    cfg = firmware_c.FirmwareConfig(
        tb.sample_period_cycles,
        fw.apply_delay_cycles,
        fw.watchdog_strobes,
        tb.filter_cycles,
        fw.encoder_check_period,
    )
    gen = generator if generator is not None else firmware_c.generate
    files = gen(loop.axes, loop.regmap, cfg)
    files["deltaservo_regs.h"] = export.c_header(loop.regmap)
    return files


def install(loop: Any) -> SilFirmware:
    """Generate and compile the loop's firmware and put its C steps on the loop's axes (in place;
    the firmware model holds the same axis objects). Returns the compiled firmware."""
    sil = SilFirmware(compile_library(firmware_files(loop)), list(loop.counts0))
    for i, ax in enumerate(loop.axes):
        ax.estimator = CompiledEstimator(ax.estimator, sil, i)
        ax.law = CompiledLaw(ax.law, sil, i)
    return sil


def run_sil(
    exp: Any,
    controller: str,
    params: Any,
    progress: Any = None,
    *,
    estimator: str = DEFAULT_ESTIMATOR,
    **options: Any,
) -> Any:
    """Run ``exp`` with ``controller`` as ``--backend model`` does, the estimators and laws in the
    compiled C. ``estimator``: the axes' velocity estimator (a name of
    ``dsp.measure.ESTIMATORS``); ``options``: those of
    :func:`~deltaservo.sim.model_loop.run_model_with`. Returns the
    :class:`~deltaservo.sim.results.Run` with ``backend="sil"``."""
    from deltaservo.sim.model_loop import HdlModelPort, run_model_with

    rate = params.timing.control_rate_hz
    keep: list[SilFirmware] = []  # the library stays loaded for the run
    return run_model_with(
        exp,
        controller,
        params,
        fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, rate),
        progress=progress,
        loop_hook=lambda loop: keep.append(install(loop)),
        backend="sil",
        estimator=estimator,
        **options,
    )
