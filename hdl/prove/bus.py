"""Proof harness around :class:`~deltaservo.hdl.bank.RegisterBank` of the default map (3 axes,
both outputs; with ServoCore's lookahead registers). The Wishbone master, the core's read-only
values, the W1C set inputs and the lock are all free.

Stated against the bank's request clock n (``req``: a request it takes), with the addresses from
the map (hdl/regmap.py), not from the bank's decoder.
"""

from __future__ import annotations

from typing import ClassVar

from amaranth import Cat, Module, Mux
from amaranth.hdl import Assert
from amaranth.lib import data

from deltaservo.hdl.bank import RegisterBank, port_name
from deltaservo.hdl.prove.harness import ProofHarness, inner, past
from deltaservo.hdl.regmap import UNMAPPED_READ_VALUE, Access, build_register_map

__all__ = ["BusHarness"]


class BusHarness(ProofHarness):
    """``check``: ``rw_only_by_own_write`` or ``answers``."""

    BUGS: ClassVar[dict[str, str]] = {
        "status_write_hits_control": "a write to STATUS (read-only) also lands in CONTROL",
        "unmapped_reads_zero": "reads outside every register block return 0",
    }
    CHECKS = ("rw_only_by_own_write", "answers")

    def __init__(self, check: str, bug: str | None = None):
        super().__init__(bug)
        if check not in self.CHECKS:
            raise ValueError(f"unknown bus check {check!r}")
        self.check = check
        self.inputs: list = []

    def build(self, m: Module, bug: str | None) -> None:
        rm = build_register_map(3, 50_000_000, "both")
        bank = RegisterBank(rm, lookahead=("APPLY_DELAY_CYCLES", "WATCHDOG_STROBES"))
        cm = self.core(m, "bank", bank)
        bus = bank.bus
        master = [bus.adr, bus.dat_w, bus.sel, bus.cyc, bus.stb, bus.we]
        self.inputs += master + [bank.lock]
        for reg in rm.definitions():
            name = port_name(reg.name)
            if reg.access is Access.RO and not reg.constant:
                self.inputs.append(getattr(bank, name).as_value() if reg.per_axis else getattr(bank, name))
            elif reg.access is Access.W1C:
                port = getattr(bank, name + "_set")
                self.inputs.append(port.as_value() if isinstance(port, data.View) else port)

        req = inner(cm, "req")
        addr = {p.label: p.address for p in rm.registers}
        if bug == "status_write_hits_control":
            with cm.If(req & bus.we & (bus.adr == addr["STATUS"])):
                cm.d.sync += inner(cm, "control_whit").eq(1)
        elif bug == "unmapped_reads_zero":
            cm.d.sync += inner(cm, "unmapped_block").eq(0)

        if self.check == "rw_only_by_own_write":
            ro_write = rm.definition("BUS_ERROR").field("ro_write").lsb
            for placed in rm.registers:
                reg = placed.register
                if reg.access is Access.RO:
                    write_ro = past(m, req & bus.we & (bus.adr == placed.address), 2)
                    m.d.comb += Assert(~write_ro | bank.bus_error[ro_write])
                    continue
                if reg.access is not Access.RW:
                    continue
                value = bank._port(placed)
                hit = req & bus.we & (bus.adr == placed.address)
                if reg.lockable:
                    hit &= ~bank.lock
                    locked = past(m, req & bus.we & (bus.adr == placed.address) & bank.lock, 2)
                    m.d.comb += Assert(~locked | bank.bus_error[ro_write])
                hit2 = past(m, hit, 2)
                sel2, dat2, prev = past(m, bus.sel, 2), past(m, bus.dat_w, 2), past(m, value, init=reg.reset)
                lanes = [
                    Mux(sel2[k], dat2[8 * k : 8 * k + 8], prev[8 * k : 8 * k + 8])
                    for k in range(-(-reg.width // 8))
                ]
                merged = Cat(*lanes)[: reg.width]
                m.d.comb += [Assert(hit2 | (value == prev)), Assert(~hit2 | (value == merged))]
        else:
            mapped = Cat(*[bus.adr == p.address for p in rm.registers]).any()
            unmapped_read = past(m, req & ~bus.we & ~mapped, 2)
            flag = rm.definition("BUS_ERROR").field("unmapped_read").lsb
            m.d.comb += [
                Assert(bus.ack == past(m, req, 2)),
                Assert(~unmapped_read | ((bus.dat_r == UNMAPPED_READ_VALUE) & bank.bus_error[flag])),
            ]
