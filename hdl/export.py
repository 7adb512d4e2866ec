"""Exports of a :class:`~deltaservo.hdl.regmap.RegisterMap`: C header, Markdown page, JSON.

All three are pure functions of the map and the host interface ``bus`` ("wishbone", the
default, or "spi": then each export also states the SPI frame of :mod:`deltaservo.hdl.spi`), with
deterministic text (no timestamps), so a committed copy can be checked for being up to date.
Addresses are Wishbone *word* addresses; a byte-addressed bridge puts register ``r`` at byte
offset ``4 * r``; the SPI command word carries the word address.
"""

from __future__ import annotations

import json

from deltaservo.hdl import spi
from deltaservo.hdl.regmap import (
    MAGIC,
    UNMAPPED_READ_VALUE,
    VERSION_MAJOR,
    VERSION_MINOR,
    Access,
    RegisterMap,
)

__all__ = ["c_header", "markdown", "json_map", "to_dict", "spi_frame", "JSON_FORMAT"]

#: value of the "format" key of the JSON export
JSON_FORMAT = "deltaservo-regmap-1"

_PREFIX = "DELTASERVO"


def _params(rm: RegisterMap) -> str:
    return f"n_axes={rm.n_axes}, output={rm.output}, clk_hz={rm.clk_hz}"


def spi_frame(rm: RegisterMap) -> dict:
    """The SPI frame of a ``bus="spi"`` build as plain data (one source for every export)."""
    return {
        "mode": 0,
        "word_bits": spi.WORD_BITS,
        "bit_order": "msb-first",
        "max_sclk_hz": spi.max_sclk_hz(rm.clk_hz),
        "sclk_min_period_cycles": spi.SCLK_MIN_PERIOD_CYCLES,
        "sclk_min_level_cycles": spi.SCLK_MIN_LEVEL_CYCLES,
        "cs_lead_min_cycles": spi.CS_LEAD_MIN_CYCLES,
        "cs_high_min_cycles": spi.CS_HIGH_MIN_CYCLES,
        "command": {
            "read_bit": spi.CMD_READ_BIT,
            "count_shift": spi.CMD_COUNT_SHIFT,
            "count_bits": 8,
            "address_shift": spi.CMD_ADDRESS_SHIFT,
            "address_bits": spi.ADDRESS_BITS,
            "max_burst_words": spi.MAX_BURST_WORDS,
        },
        "status": {
            "sync": spi.STATUS_SYNC,
            "sync_shift": 24,
            "frame_error_bit": spi.STATUS_FRAME_ERROR_BIT,
            "bus_error_bit": spi.STATUS_BUS_ERROR_BIT,
        },
    }


def _check_bus(bus):
    from deltaservo.hdl.top import BUS_KINDS  # the one list of host interfaces

    if bus not in BUS_KINDS:
        raise ValueError(f"bus must be one of {', '.join(BUS_KINDS)}, not {bus!r}")


def _spi_c_lines(rm):
    f = spi_frame(rm)
    c, st = f["command"], f["status"]
    p = f"{_PREFIX}_SPI"
    return [
        "",
        "/* SPI host interface: mode 0, 32-bit words MSB first. Frame = command word (MISO: status",
        " * word), then N data words (read: MISO, write: MOSI); the address auto-increments. */",
        f"#define {p}_MAX_SCLK_HZ {int(f['max_sclk_hz'])}u",
        (
            f"#define {p}_CS_LEAD_MIN_CYCLES {f['cs_lead_min_cycles']}u "
            "/* FPGA clocks, CS low to first SCLK rise */"
        ),
        f"#define {p}_CS_HIGH_MIN_CYCLES {f['cs_high_min_cycles']}u /* FPGA clocks between frames */",
        f"#define {p}_CMD_READ 0x{1 << c['read_bit']:08X}u",
        f"#define {p}_CMD_COUNT_SHIFT {c['count_shift']}u",
        f"#define {p}_CMD_ADDRESS_SHIFT {c['address_shift']}u",
        f"#define {p}_MAX_BURST_WORDS {c['max_burst_words']}u",
        (
            f"#define {p}_CMD(read, address, count) (((read) ? {p}_CMD_READ : 0u) | "
            f"((unsigned long)(count) << {c['count_shift']}) | "
            f"((unsigned long)(address) << {c['address_shift']}))"
        ),
        f"#define {p}_STATUS_SYNC_MASK 0xFF000000u",
        f"#define {p}_STATUS_SYNC 0x{st['sync'] << st['sync_shift']:08X}u",
        f"#define {p}_STATUS_FRAME_ERROR 0x{1 << st['frame_error_bit']:08X}u",
        f"#define {p}_STATUS_BUS_ERROR 0x{1 << st['bus_error_bit']:08X}u",
    ]


def _spi_markdown_lines(rm):
    f = spi_frame(rm)
    c, st = f["command"], f["status"]
    return [
        "",
        "## SPI host interface",
        "",
        (
            f"Mode 0 (CPOL 0, CPHA 0), 32-bit words MSB first, SCLK ≤ {f['max_sclk_hz'] / 1e6:g} MHz "
            f"(clk / {f['sclk_min_period_cycles']}; high and low ≥ {f['sclk_min_level_cycles']} clocks), "
            f"CS̄ low ≥ {f['cs_lead_min_cycles']} clocks before the first SCLK rise, CS̄ high ≥ "
            f"{f['cs_high_min_cycles']} clocks between frames."
        ),
        "",
        "| word | MOSI | MISO |",
        "|---|---|---|",
        (
            f"| 0 (command) | [{c['read_bit']}] 1 = read, 0 = write; [23:{c['count_shift']}] N data words "
            f"(0..{c['max_burst_words']}); [15:{c['address_shift']}] first word address; other bits 0 | "
            f"status: [31:24] 0x{st['sync']:02X}, [{st['bus_error_bit']}] bus_error (STATUS.bus_error), "
            f"[{st['frame_error_bit']}] frame_error (previous frames) |"
        ),
        "| 1..N, read | ignored | register at address + i − 1 |",
        "| 1..N, write | word for address + i − 1 | 0 |",
        "",
        (
            "frame_error: CS̄ rising mid-word or before N data words, a word beyond N, or an address "
            "beyond the map's address width (the frame is then ignored)."
        ),
    ]


def c_header(rm: RegisterMap, bus: str = "wishbone") -> str:
    """C header: ``DELTASERVO_<REG>_ADDR`` (per-axis: ``DELTASERVO_<REG>_ADDR(axis)`` and
    ``DELTASERVO_<REG>_<i>_ADDR``), ``_RESET``, and ``DELTASERVO_<REG>_<FIELD>_SHIFT/_MASK``;
    with ``bus="spi"`` also ``DELTASERVO_SPI_*`` (frame fields, maximum SCLK)."""
    _check_bus(bus)
    guard = f"{_PREFIX}_REGS_H"
    out = [
        f"/* deltaservo register map ({_params(rm)}); generated by `deltaservo hdl`, do not edit.",
        " * Addresses are Wishbone word addresses (byte offset = 4 * address). */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define {_PREFIX}_MAGIC 0x{MAGIC:08X}u",
        f"#define {_PREFIX}_VERSION_MAJOR {VERSION_MAJOR}u",
        f"#define {_PREFIX}_VERSION_MINOR {VERSION_MINOR}u",
        f"#define {_PREFIX}_N_AXES {rm.n_axes}u",
        f"#define {_PREFIX}_CLK_HZ {rm.clk_hz}u",
        f"#define {_PREFIX}_HAS_DAC {int(rm.has_dac)}u",
        f"#define {_PREFIX}_HAS_PWM {int(rm.has_pwm)}u",
        f"#define {_PREFIX}_ADDR_WIDTH {rm.addr_width}u",
        f"#define {_PREFIX}_AXIS_BASE 0x{rm.axis_base:02X}u",
        f"#define {_PREFIX}_AXIS_STRIDE 0x{rm.axis_stride:02X}u",
        f"#define {_PREFIX}_UNMAPPED_READ_VALUE 0x{UNMAPPED_READ_VALUE:08X}u",
    ]
    for reg in rm.definitions():
        name = f"{_PREFIX}_{reg.name}"
        out += ["", f"/* {reg.name} ({reg.access.value}, {reg.width} bits): {reg.description} */"]
        if reg.per_axis:
            offset = rm.get(reg.name, 0).address - rm.axis_base
            out.append(
                f"#define {name}_ADDR(axis) ({_PREFIX}_AXIS_BASE + {_PREFIX}_AXIS_STRIDE * "
                f"(unsigned)(axis) + 0x{offset:02X}u)"
            )
            for a in range(rm.n_axes):
                out.append(f"#define {name}_{a}_ADDR 0x{rm.address(reg.name, a):02X}u")
        else:
            out.append(f"#define {name}_ADDR 0x{rm.address(reg.name):02X}u")
        out.append(f"#define {name}_RESET 0x{reg.reset:08X}u")
        for f in reg.fields:
            out.append(f"#define {name}_{f.name.upper()}_SHIFT {f.lsb}u")
            out.append(f"#define {name}_{f.name.upper()}_MASK 0x{f.mask:08X}u")
    if bus == "spi":
        out += _spi_c_lines(rm)
    out += ["", f"#endif /* {guard} */", ""]
    return "\n".join(out)


_ACCESS_TEXT = {
    Access.RO: "read-only; writes ignored and flagged in BUS_ERROR.ro_write",
    Access.RW: "read/write",
    Access.WO: "write 1 to pulse a bit for one clock; reads 0",
    Access.W1C: "sticky, set by hardware; write 1 to clear",
}


def markdown(rm: RegisterMap, bus: str = "wishbone") -> str:
    """Markdown register page: summary table, access legend, one field table per register; with
    ``bus="spi"`` a section on the SPI frame."""
    _check_bus(bus)
    out = [
        "# deltaservo registers",
        "",
        f"Generated by `deltaservo hdl regmap --format markdown` for {_params(rm)}; do not edit by hand.",
        "**The addresses move with the build** (`--axes`, `--output`, the project's `[build]`): take",
        "them from the header or JSON generated for your build (`hdl regmap`, `export-coeffs`), never",
        "from this page.",
        "",
        "Addresses are Wishbone word addresses (32-bit data; byte offset = 4 × address). Per-axis",
        (
            f"registers of axis *i* sit at `0x{rm.axis_base:02X} + 0x{rm.axis_stride:02X}·i + offset`. "
            f"Unmapped reads return `0x{UNMAPPED_READ_VALUE:08X}` and set BUS_ERROR.unmapped_read; "
            "unmapped writes set BUS_ERROR.unmapped_write."
        ),
        "",
        "| address | register | access | width | reset | description |",
        "|---|---|---|---:|---|---|",
    ]
    for reg in rm.definitions():
        if reg.per_axis:
            a0 = rm.address(reg.name, 0)
            addr = f"`0x{a0:02X}` + 0x{rm.axis_stride:02X}·i"
            name = f"{reg.name}_i"
        else:
            addr, name = f"`0x{rm.address(reg.name):02X}`", reg.name
        flags = [
            w
            for w, on in (
                ("signed", reg.signed),
                ("latched on strobe", reg.snapshot),
                ("constant", reg.constant),
            )
            if on
        ]
        extra = f" ({', '.join(flags)})" if flags else ""
        out.append(
            f"| {addr} | {name} | {reg.access.value} | {reg.width} | `0x{reg.reset:X}` | "
            f"{reg.description}{extra} |"
        )
    out += ["", "Access types:", ""]
    out += [f"- **{a.value}**: {text}" for a, text in _ACCESS_TEXT.items()]
    for reg in rm.definitions():
        if not reg.fields:
            continue
        out += ["", f"## {reg.name}", "", "| bits | field | description |", "|---|---|---|"]
        for f in reg.fields:
            bits = f"{f.lsb}" if f.width == 1 else f"{f.msb}:{f.lsb}"
            out.append(f"| {bits} | {f.name} | {f.description} |")
    if bus == "spi":
        out += _spi_markdown_lines(rm)
    out.append("")
    return "\n".join(out)


def to_dict(rm: RegisterMap, bus: str = "wishbone") -> dict:
    """The map as plain data (what :func:`json_map` serialises); ``"bus"`` names the host
    interface, and a ``bus="spi"`` build adds ``"spi_frame"`` (:func:`spi_frame`)."""
    _check_bus(bus)
    out = {
        "format": JSON_FORMAT,
        "magic": MAGIC,
        "version": [VERSION_MAJOR, VERSION_MINOR],
        "n_axes": rm.n_axes,
        "clk_hz": rm.clk_hz,
        "output": rm.output,
        "addr_width": rm.addr_width,
        "axis_base": rm.axis_base,
        "axis_stride": rm.axis_stride,
        "unmapped_read_value": UNMAPPED_READ_VALUE,
        "registers": [
            {
                "name": p.name,
                "label": p.label,
                "axis": p.axis,
                "address": p.address,
                "access": p.register.access.value,
                "width": p.register.width,
                "reset": p.register.reset,
                "signed": p.register.signed,
                "snapshot": p.register.snapshot,
                "constant": p.register.constant,
                "description": p.register.description,
                "fields": [
                    {"name": f.name, "lsb": f.lsb, "width": f.width, "description": f.description}
                    for f in p.register.fields
                ],
            }
            for p in rm.registers
        ],
        "bus": bus,
    }
    if bus == "spi":
        out["spi_frame"] = spi_frame(rm)
    return out


def json_map(rm: RegisterMap, bus: str = "wishbone") -> str:
    """JSON text of :func:`to_dict` (indented, trailing newline)."""
    return json.dumps(to_dict(rm, bus), indent=1) + "\n"
