"""``--backend pil``: the generated C cross-compiled for a Cortex-M4 and run on an emulated CPU
(unicorn) in place of the Python laws; the oracle is the model backend, word for word, on a
0.2 s window of both experiments. A missing cross-compiler is one line naming what to install."""

from __future__ import annotations

import dataclasses
import shutil
import sys

import pytest

from deltaservo.sim import cli
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import RobotParams

needs_arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="needs gcc-arm-none-eabi")
DURATION_S = 0.2


@needs_arm
@pytest.mark.parametrize("controller", ["mdds", "pid-tuned"])
@pytest.mark.parametrize("experiment", ["step", "trajectory"])
def test_pil_command_words_identical_to_model_backend_on_an_emulated_cortex_m4(experiment, controller):
    pytest.importorskip("unicorn")
    from deltaservo.sim.pil import run_pil

    exp = dataclasses.replace(EXPERIMENTS[experiment], duration_s=DURATION_S)
    model = run_model(exp, controller, RobotParams())
    got = []
    pil = run_pil(exp, controller, RobotParams(), on_firmware=got.append)
    assert pil.backend == "pil"
    assert len(pil.meta.isr_commands) == 200 and sum(any(c) for c in model.meta.isr_commands if c) > 100
    for k, (a, b) in enumerate(zip(model.meta.isr_commands, pil.meta.isr_commands)):
        assert a == b, f"strobe {k}: model {a}, pil {b}"
    calls = got[0].per_call
    assert len(calls["ds_law"]) == len(calls["ds_estimate"]) == 3 * 200  # every step ran emulated
    assert min(calls["ds_law"]) > 50  # and executed real code


def test_pil_without_the_cross_compiler_is_one_line_naming_the_package(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))  # no arm-none-eabi-gcc on it
    out = tmp_path / "out"
    assert (
        cli.main(
            [
                "experiment",
                "step",
                "--backend",
                "pil",
                "--controller",
                "mdds",
                "--no-plots",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "gcc-arm-none-eabi" in err
    assert not out.exists()


@needs_arm
def test_pil_without_the_emulator_is_one_line_naming_the_pip_package(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "unicorn", None)  # import unicorn raises ImportError
    out = tmp_path / "out"
    args = ["experiment", "step", "--backend", "pil", "--controller", "mdds", "--no-plots", "--out", str(out)]
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install unicorn" in err
    assert not out.exists()


@needs_arm
def test_whole_interrupt_on_the_emulator_makes_the_firmware_models_register_accesses(monkeypatch):
    """ds_control_isr on the emulated CPU, the FPGA registers as MMIO: the same reads and writes in
    the same order as ServoFirmware.interrupt for the same read data."""
    pytest.importorskip("unicorn")
    import random
    import struct

    from deltaservo.firmware_model.bus import drive
    from deltaservo.sim import pil as P
    from deltaservo.sim.model_loop import build_loop
    from deltaservo.sim.sil import firmware_files

    loop = build_loop(dataclasses.replace(EXPERIMENTS["step"], duration_s=0.05), "mdds", RobotParams())
    fw, rm = loop.firmware, loop.regmap
    words: dict[int, int] = {}
    c_log: list[tuple[str, int, int]] = []

    def rd(addr):
        c_log.append(("read", addr, words.get(addr, 0)))
        return words.get(addr, 0)

    cpu = P.Cortex(
        P.cross_compile(firmware_files(loop)),
        mmio_read=rd,
        mmio_write=lambda a, v: c_log.append(("write", a, v)),
    )
    cpu.emu.mem_write(P.SCRATCH, struct.pack("<3i", *loop.counts0))
    cpu.call("ds_init", P.FW_ADDR, P.SCRATCH)
    py_log: list[tuple[str, int, int]] = []

    def access(tx):
        if tx.kind == "read":
            py_log.append(("read", tx.address, words.get(tx.address, 0)))
            return words.get(tx.address, 0)
        py_log.append(("write", tx.address, tx.value))
        return None

    drive(fw.configure(), access)
    cpu.call("ds_configure", P.FW_ADDR)
    assert c_log == py_log
    loop.start(1000)
    taken = []
    take = fw.reference.take
    monkeypatch.setattr(fw.reference, "take", lambda k, bus, t: taken.append(take(k, bus, t)) or taken[-1])
    rng = random.Random(3)
    for k in range(12):
        c_log.clear()
        py_log.clear()
        words[rm.address("SEQ")] = k + 1
        for i in range(rm.n_axes):
            words[rm.address("POSITION", i)] = rng.getrandbits(32)
            words[rm.address("ENC_ERRORS", i)] = rng.getrandbits(16)
        drive(fw.interrupt(k), access)
        cpu.emu.mem_write(P.MAILBOX, b"".join(struct.pack("<qii", *r) for r in taken[-1]))
        before = cpu.instructions()
        cpu.call("ds_control_isr", P.FW_ADDR)
        assert c_log == py_log, f"strobe {k}"
        assert cpu.instructions() - before > 300  # the whole interrupt ran on the emulated core
