"""The generated ``ds_configure`` and ``ds_control_isr`` against the firmware model
(:class:`~deltaservo.firmware_model.interrupt.ServoFirmware`): the same register accesses in the
same order with the same written words, interrupt after interrupt, for the same read data."""

from __future__ import annotations

import ctypes
import dataclasses
import random
import shutil

import pytest

from deltaservo.firmware_model.bus import drive
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import build_loop
from deltaservo.sim.params import RobotParams
from deltaservo.sim.sil import compile_library, firmware_files

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a host C compiler (cc)")

#: the integrator's functions over a table of register words; every access logged
HARNESS = r"""
#include "deltaservo_control.h"
static uint32_t words[256];
static uint32_t acc[4096][3];
static uint32_t n_acc;
static ds_ref_t refs[DS_N_AXES];
static void note(uint32_t kind, uint32_t addr, uint32_t value) {
    if (n_acc < 4096u) { acc[n_acc][0] = kind; acc[n_acc][1] = addr; acc[n_acc][2] = value; n_acc++; }
}
void h_word(uint32_t addr, uint32_t value) { words[addr & 255u] = value; }
void h_ref(uint32_t axis, int64_t p, int32_t v, int32_t a) {
    refs[axis].position = p; refs[axis].velocity = v; refs[axis].acceleration = a;
}
uint32_t h_count(void) { return n_acc; }
uint32_t h_get(uint32_t i, uint32_t j) { return acc[i][j]; }
void h_clear(void) { n_acc = 0u; }
uint32_t h_seq_misses(const ds_firmware_t *fw) { return fw->seq_misses; }
uint32_t ds_read(uint32_t addr) { note(0u, addr, words[addr & 255u]); return words[addr & 255u]; }
void ds_write(uint32_t addr, uint32_t value) { note(1u, addr, value); }
void ds_reference(uint32_t strobe, uint32_t axis, ds_ref_t *ref) { (void)strobe; *ref = refs[axis]; }
"""


def _c_log(lib):
    return [
        (("read", "write")[lib.h_get(i, 0)], lib.h_get(i, 1), lib.h_get(i, 2)) for i in range(lib.h_count())
    ]


@pytest.mark.parametrize("controller", ["mdds", "pid-paper"])
def test_generated_interrupt_makes_the_firmware_models_accesses_in_its_order(
    tmp_path, monkeypatch, controller
):
    monkeypatch.setenv("DELTASERVO_SIL_CACHE", str(tmp_path))
    exp = dataclasses.replace(EXPERIMENTS["step"], duration_s=0.05)
    loop = build_loop(exp, controller, RobotParams())
    lib = ctypes.CDLL(str(compile_library(firmware_files(loop), stubs=HARNESS)))
    lib.h_get.restype = lib.h_count.restype = lib.ds_firmware_size.restype = ctypes.c_uint32
    for f, args in (
        (lib.h_word, [ctypes.c_uint32] * 2),
        (lib.h_get, [ctypes.c_uint32] * 2),
        (lib.h_ref, [ctypes.c_uint32, ctypes.c_int64, ctypes.c_int32, ctypes.c_int32]),
    ):
        f.argtypes = args
    fw_c = ctypes.create_string_buffer(lib.ds_firmware_size())
    lib.ds_init(fw_c, (ctypes.c_int32 * 3)(*loop.counts0))
    fw, rm = loop.firmware, loop.regmap
    words: dict[int, int] = {}
    py_log: list[tuple[str, int, int]] = []

    def access(tx):
        if tx.kind == "read":
            py_log.append(("read", tx.address, words.get(tx.address, 0)))
            return words.get(tx.address, 0)
        py_log.append(("write", tx.address, tx.value))
        return None

    drive(fw.configure(), access)
    lib.ds_configure(fw_c)
    assert _c_log(lib) == py_log and len(py_log) == 5 + rm.n_axes  # ..., TRIGGER.arm, CONTROL
    loop.start(1000)
    taken = []
    take = fw.reference.take
    monkeypatch.setattr(fw.reference, "take", lambda k, bus, t: taken.append(take(k, bus, t)) or taken[-1])
    rng = random.Random(controller)
    for k in range(25):
        py_log.clear()
        lib.h_clear()
        seq = k + 1 if k != 7 else 99  # one missed strobe
        for name, axis, value in [("SEQ", None, seq), ("STATUS", None, rng.getrandbits(8))] + [
            (r, i, rng.getrandbits(32) if r == "POSITION" and k % 3 else rng.getrandbits(12))
            for r in ("POSITION", "ENC_ERRORS")
            for i in range(rm.n_axes)
        ]:
            addr = rm.address(name, axis) if axis is not None else rm.address(name)
            words[addr] = value
            lib.h_word(addr, value)
        result = drive(fw.interrupt(k), access)
        for i, ref in enumerate(taken[-1]):
            lib.h_ref(i, *ref)
        lib.ds_control_isr(fw_c)
        assert _c_log(lib) == py_log, f"strobe {k}"
        assert len(py_log) >= 2 + 3 + 3 + 1  # SEQ, STATUS, POSITION_i, COMMAND_i, TRIGGER
        assert any(cmd for cmd in result.commands) or k == 0
    lib.h_seq_misses.restype = ctypes.c_uint32
    assert lib.h_seq_misses(fw_c) == 1  # strobe 7's SEQ
