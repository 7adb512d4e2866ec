"""Processor in the loop (``--backend pil``): the generated C cross-compiled for a Cortex-M4 and
run on an emulated CPU (unicorn), in place of the Python estimator and law steps.

As :mod:`deltaservo.sim.sil`, everything else is the model backend's: the firmware model's
interrupt sequence and bus timing, the FPGA model, the plant. Per axis and strobe the emulator
runs ``ds_estimate`` and ``ds_law`` (Thumb-2, ``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -O2``,
freestanding, the strict warning flags as errors) on a ``ds_firmware_t`` in its RAM, and counts
every executed instruction. :func:`measure_isr` runs the whole ``ds_control_isr`` with the FPGA's
registers as memory-mapped I/O.

Cycles are an estimate from the executed instruction mix (unicorn is not cycle-accurate), the
Cortex-M4 TRM's timings: data processing and multiplies (MUL, MLA, UMULL, SMULL, UMLAL, SMLAL) 1,
single load or store 2, LDRD/STRD 3, LDM/STM/PUSH/POP 1 + registers, SDIV/UDIV 12 (worst), a
taken branch 1 + 2 (pipeline refill), a branch not taken 1, a write to the PC by POP or LDM 2 more.
"""

from __future__ import annotations

import hashlib
import pathlib
import re
import shutil
import struct
import subprocess
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from deltaservo.dsp.measure import QMeasurement
from deltaservo.firmware_model import firmware_c
from deltaservo.sim.controllers import DEFAULT_ESTIMATOR
from deltaservo.sim.sil import CompiledEstimator, CompiledLaw, firmware_files

__all__ = [
    "PilError",
    "check_tools",
    "ARM_CC",
    "ARM_FLAGS",
    "CrossBuild",
    "cross_compile",
    "Cortex",
    "PilFirmware",
    "install",
    "run_pil",
    "measure_isr",
    "cycles_of_mix",
]

ARM_CC = "arm-none-eabi-gcc"
ARM_FLAGS = (
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-Wconversion",
    "-mcpu=cortex-m4",
    "-mthumb",
    "-O2",
    "-ffreestanding",
    "-nostdlib",
    "-ffunction-sections",
)
FLASH, RAM, RAM_SIZE, MMIO = 0x0, 0x2000_0000, 0x4_0000, 0x4000_0000
FW_ADDR, SCRATCH, MAILBOX, STACK_TOP = RAM, RAM + 0x1000, RAM + 0x3_F000, RAM + 0x3_E000

#: the integrator's functions on the emulated board: registers at MMIO + 4·address, the host's
#: reference samples in a RAM mailbox
GLUE = f"""#include "deltaservo_control.h"
#define DS_MMIO ((volatile uint32_t *)0x{MMIO:08X}u)
#define DS_MAILBOX ((const ds_ref_t *)0x{MAILBOX:08X}u)
uint32_t ds_read(uint32_t addr) {{ return DS_MMIO[addr]; }}
void ds_write(uint32_t addr, uint32_t value) {{ DS_MMIO[addr] = value; }}
void ds_reference(uint32_t strobe, uint32_t axis, ds_ref_t *ref) {{ (void)strobe; *ref = DS_MAILBOX[axis]; }}
"""
_ENTRIES = ("ds_init", "ds_configure", "ds_control_isr", "ds_estimate", "ds_law", "ds_firmware_size")


class PilError(OSError):
    """The cross-compiler or the emulator is missing, or refused the firmware (one line)."""


@dataclass(frozen=True)
class CrossBuild:
    """A linked image: ``image`` (flat, from address 0), ``symbols`` name -> address,
    ``code`` address -> (mnemonic, operands) of every instruction."""

    image: bytes
    symbols: dict[str, int]
    code: dict[int, tuple[str, str]]


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise PilError(
            f"{name} not found: install the ARM cross-compiler "
            "(apt-get install gcc-arm-none-eabi binutils-arm-none-eabi)"
        )
    return path


def check_tools() -> None:
    """:class:`PilError` naming what to install unless the cross tools and unicorn are there."""
    for t in ("gcc", "objcopy", "nm", "objdump"):
        _tool(f"arm-none-eabi-{t}")
    try:
        import unicorn  # noqa: F401
    except ImportError:
        raise PilError(
            "the unicorn CPU emulator is missing: pip install unicorn (or the project's 'pil' extra)"
        ) from None


def cross_compile(files: dict[str, str]) -> CrossBuild:
    """Cross-compile the firmware ``files`` with :data:`GLUE` for the emulated Cortex-M4."""
    cc = _tool(ARM_CC)
    objcopy, nm, objdump = (_tool(f"arm-none-eabi-{t}") for t in ("objcopy", "nm", "objdump"))
    work = pathlib.Path(tempfile.mkdtemp(prefix="pil-"))
    try:
        for name, text in {**files, "pil_glue.c": GLUE}.items():
            (work / name).write_text(text)
        link = ["-Wl,--gc-sections,-Ttext=0x0,-e,ds_control_isr"] + [f"-Wl,-u,{e}" for e in _ENTRIES]
        cmd = [cc, *ARM_FLAGS, *link, "-o", "fw.elf", firmware_c.SOURCE, "pil_glue.c", "-lgcc"]
        proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["(no message)"])[0]
            raise PilError(f"{ARM_CC} refused the generated C: {first}")
        subprocess.run([objcopy, "-O", "binary", "fw.elf", "fw.bin"], cwd=work, check=True)
        syms = {}
        for line in subprocess.run(
            [nm, "fw.elf"], cwd=work, capture_output=True, text=True, check=True
        ).stdout.splitlines():
            parts = line.split()
            if len(parts) == 3:
                syms[parts[2]] = int(parts[0], 16)
        code = {}
        dis = subprocess.run(
            [objdump, "-d", "fw.elf"], cwd=work, capture_output=True, text=True, check=True
        ).stdout
        for m in re.finditer(r"^\s*([0-9a-f]+):\s+(?:[0-9a-f]{4}\s?)+\s+(\S+)\s*([^;<\n]*)", dis, re.M):
            code[int(m.group(1), 16)] = (m.group(2), m.group(3).strip())
        return CrossBuild((work / "fw.bin").read_bytes(), syms, code)
    finally:
        shutil.rmtree(work, ignore_errors=True)


_COND = "eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al"


def _base(mnemonic: str) -> str:
    m = mnemonic.split(".")[0]
    return "b" if re.fullmatch(f"b(?:{_COND})", m) else m


def _cycles(mnemonic: str, operands: str, taken: bool) -> int:
    """Estimated cycles of one executed instruction (see the module docstring)."""
    base = _base(mnemonic)
    if base in ("push", "pop", "ldm", "ldmia", "stm", "stmia", "stmdb", "ldmdb"):
        n = operands.count(",") + 1
        return 1 + n + (2 if "pc" in operands and base in ("pop", "ldm", "ldmia") else 0)
    if base in ("ldrd", "strd"):
        return 3
    if base.startswith(("ldr", "str")):
        return 2
    if base in ("sdiv", "udiv"):
        return 12
    if base in ("tbb", "tbh"):
        return 5  # a table load and a taken branch
    if base in ("bl", "bx", "blx"):
        return 3
    if base in ("b", "cbz", "cbnz"):
        return 3 if taken else 1
    return 1


def _class(mnemonic: str) -> str:
    base = _base(mnemonic)
    if base.startswith(("ldr", "str", "ldm", "stm", "push", "pop")):
        return "load/store"
    if "mul" in base or "mla" in base or "mls" in base:
        return "multiply"
    if "div" in base:
        return "divide"
    if base in ("b", "bl", "bx", "blx", "cbz", "cbnz", "tbb", "tbh"):
        return "branch"
    return "other"


def cycles_of_mix(build: CrossBuild, hits: Counter, taken: Counter) -> tuple[int, dict[str, int]]:
    """(estimated cycles, instruction classes -> count) of executed ``hits`` (address -> count),
    ``taken`` (address of a taken branch -> count)."""
    total, mix = 0, Counter()
    for addr, n in hits.items():
        mn, ops = build.code.get(addr, ("?", ""))
        k_taken = taken.get(addr, 0)
        total += _cycles(mn, ops, True) * k_taken + _cycles(mn, ops, False) * (n - k_taken)
        mix[_class(mn)] += n
    return total, dict(mix)


@dataclass
class Cortex:
    """An emulated Cortex-M4 (unicorn, Thumb, M-class) with ``build`` in flash; ``mmio_read(addr)``
    / ``mmio_write(addr, value)`` answer the FPGA's registers (word addresses)."""

    build: CrossBuild
    mmio_read: Any = None
    mmio_write: Any = None
    count: bool = True
    hits: Counter = field(default_factory=Counter)
    taken: Counter = field(default_factory=Counter)

    def __post_init__(self) -> None:
        try:
            import unicorn as uc
            from unicorn import arm_const
        except ImportError:
            raise PilError("the unicorn CPU emulator is missing: pip install unicorn") from None
        self._arm = arm_const
        emu = uc.Uc(uc.UC_ARCH_ARM, uc.UC_MODE_THUMB | uc.UC_MODE_MCLASS)
        emu.ctl_set_cpu_model(arm_const.UC_CPU_ARM_CORTEX_M4)
        size = (len(self.build.image) + 0xFFF) & ~0xFFF
        self.halt = size
        emu.mem_map(FLASH, size + 0x1000)
        emu.mem_write(FLASH, self.build.image)
        emu.mem_write(self.halt, b"\xfe\xe7")  # b . : the return address of every call
        emu.mem_map(RAM, RAM_SIZE)
        emu.mmio_map(
            MMIO,
            0x1000,
            lambda _e, off, _s, _d: int(self.mmio_read(off // 4)) & 0xFFFFFFFF,
            None,
            lambda _e, off, _s, v, _d: self.mmio_write(off // 4, v),
            None,
        )
        if self.count:
            prev = [0, 0]

            def on_code(_e: Any, addr: int, size: int, _d: Any) -> None:
                self.hits[addr] += 1
                if prev[1] and addr != prev[0] + prev[1]:
                    self.taken[prev[0]] += 1
                prev[0], prev[1] = addr, size

            emu.hook_add(uc.UC_HOOK_CODE, on_code)
        self.emu = emu

    def call(self, name: str, *args: int) -> int:
        """Run function ``name`` with up to 4 word arguments; returns r0 (unsigned)."""
        a, emu = self._arm, self.emu
        for reg, v in zip((a.UC_ARM_REG_R0, a.UC_ARM_REG_R1, a.UC_ARM_REG_R2, a.UC_ARM_REG_R3), args):
            emu.reg_write(reg, v & 0xFFFFFFFF)
        emu.reg_write(a.UC_ARM_REG_SP, STACK_TOP)
        emu.reg_write(a.UC_ARM_REG_LR, self.halt | 1)
        emu.emu_start(self.build.symbols[name] | 1, self.halt)
        return int(emu.reg_read(a.UC_ARM_REG_R0))

    def instructions(self) -> int:
        """Instructions executed so far (the halt loop excluded)."""
        return sum(n for a, n in self.hits.items() if a != self.halt)

    def reset_counts(self) -> None:
        self.hits.clear()
        self.taken.clear()


class PilFirmware:
    """The firmware on the emulated CPU: ``estimate`` / ``law`` as :class:`~deltaservo.sim.sil.
    SilFirmware`'s; ``per_call`` (function -> list of instructions per call) when counting."""

    def __init__(self, build: CrossBuild, home_counts: list[int], count: bool = True):
        self.cpu = Cortex(build, count=count)
        mem = self.cpu.emu.mem_write
        mem(SCRATCH, struct.pack(f"<{len(home_counts)}i", *home_counts))
        self.cpu.call("ds_init", FW_ADDR, SCRATCH)
        self.cpu.reset_counts()
        self.per_call: dict[str, list[int]] = {"ds_estimate": [], "ds_law": []}
        self.count = count

    def _run(self, name: str, *args: int) -> int:
        before = self.cpu.instructions() if self.count else 0
        r = self.cpu.call(name, *args)
        if self.count:
            self.per_call[name].append(self.cpu.instructions() - before)
        return r

    def cycles(self) -> tuple[int, int, dict[str, int]]:
        """(instructions, estimated cycles, instruction classes) of every call so far."""
        cyc, mix = cycles_of_mix(self.cpu.build, self.cpu.hits, self.cpu.taken)
        return self.cpu.instructions(), cyc, mix

    def estimate(self, axis: int, words: tuple[int, ...]) -> QMeasurement:
        emu, w, m = self.cpu.emu, SCRATCH, SCRATCH + 0x100
        emu.mem_write(w, struct.pack(f"<{len(words)}q", *words))
        self._run("ds_estimate", FW_ADDR, axis, w, m)
        return QMeasurement(*struct.unpack("<qq", emu.mem_read(m, 16)))

    def law(self, axis: int, meas: QMeasurement, ref: Any) -> int:
        emu, m, r = self.cpu.emu, SCRATCH + 0x100, SCRATCH + 0x200
        emu.mem_write(m, struct.pack("<qq", *meas))
        emu.mem_write(r, struct.pack("<qii", *ref))
        cmd = self._run("ds_law", FW_ADDR, axis, m, r)
        return cmd - (1 << 32) if cmd >> 31 else cmd


_BUILDS: dict[str, CrossBuild] = {}


def _cached_build(files: dict[str, str]) -> CrossBuild:
    key = hashlib.sha256(repr(sorted(files.items())).encode()).hexdigest()
    if key not in _BUILDS:
        _BUILDS[key] = cross_compile(files)
    return _BUILDS[key]


def install(loop: Any, count: bool = True) -> PilFirmware:
    """Cross-compile the loop's firmware and put its emulated steps on the loop's axes."""
    pil = PilFirmware(_cached_build(firmware_files(loop)), list(loop.counts0), count)
    for i, ax in enumerate(loop.axes):
        ax.estimator = CompiledEstimator(ax.estimator, pil, i)
        ax.law = CompiledLaw(ax.law, pil, i)
    return pil


def run_pil(
    exp: Any,
    controller: str,
    params: Any,
    progress: Any = None,
    on_firmware: Any = None,
    *,
    estimator: str = DEFAULT_ESTIMATOR,
    **options: Any,
) -> Any:
    """Run ``exp`` as ``--backend model`` does, the estimators and laws on the emulated
    Cortex-M4; ``on_firmware(pil)`` receives the :class:`PilFirmware` (instruction counts);
    ``estimator``: the axes' velocity estimator (a name of ``dsp.measure.ESTIMATORS``).
    Returns the :class:`~deltaservo.sim.results.Run` with ``backend="pil"``."""
    from deltaservo.sim.model_loop import HdlModelPort, run_model_with

    check_tools()  # before anything runs: one line naming what to install
    rate = params.timing.control_rate_hz

    def hook(loop: Any) -> None:
        pil = install(loop, count=on_firmware is not None)
        if on_firmware is not None:
            on_firmware(pil)

    return run_model_with(
        exp,
        controller,
        params,
        fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, rate),
        progress=progress,
        loop_hook=hook,
        backend="pil",
        estimator=estimator,
        **options,
    )


def measure_isr(
    files: dict[str, str],
    words: dict[int, int],
    refs: list[tuple[int, int, int]],
    home_counts: list[int],
    seq_addr: int,
    strobes: int = 10,
) -> list[tuple[int, int, dict[str, int]]]:
    """Run ``ds_control_isr`` ``strobes`` times with the registers answering ``words`` (address
    -> word; the SEQ register at ``seq_addr`` reads k + 1): per interrupt (instructions,
    estimated cycles, instruction classes)."""
    build = _cached_build(files)
    state = {"k": 0}

    def rd(addr: int) -> int:
        if addr == seq_addr:
            return state["k"] + 1
        return words.get(addr, 0)

    cpu = Cortex(build, mmio_read=rd, mmio_write=lambda a, v: None)
    cpu.emu.mem_write(SCRATCH, struct.pack(f"<{len(home_counts)}i", *home_counts))
    cpu.emu.mem_write(MAILBOX, b"".join(struct.pack("<qii", *r) for r in refs))
    cpu.call("ds_init", FW_ADDR, SCRATCH)
    out = []
    for k in range(strobes):
        state["k"] = k
        cpu.reset_counts()
        cpu.call("ds_control_isr", FW_ADDR)
        cyc, mix = cycles_of_mix(build, cpu.hits, cpu.taken)
        out.append((cpu.instructions(), cyc, mix))
    return out
