"""The co-simulation testbench top (``cosim_tb``), rendered as Verilog text for one core build.

Everything that happens on every clock lives here, in HDL, so that Python wakes only at the plant
and bus rate:

* the clock (``clk``, a Verilog ``always #half``), a 64-bit ``raw_cycle`` counter, the core's
  reset (``rst`` high for raw cycles 0 .. :data:`RESET_CYCLES` - 1) and ``cycle`` = raw cycle -
  :data:`RESET_CYCLES`, the time base's numbering (0 = first cycle after reset);
* per axis an **encoder emulator**: Python writes a count target, the cycle of the first edge
  and the edge spacing (``enc_target_i``, ``enc_first_i``, ``enc_spacing_i``) and toggles bit i of
  ``enc_load``; the emulator then walks its count to the target, one x4 edge every spacing
  cycles, and drives ``enc_a``/``enc_b`` from the count plus ``enc_phase_i`` (the resting
  phase, so the pins of count 0 can be any quadrature state) through :func:`quadrature_pins`. A fault
  injector XORs ``inj_mask_i`` (bit 0 = A, bit 1 = B) onto the pins for ``inj_len_i`` cycles,
  ``inj_count_i`` times every ``inj_period_i`` cycles from cycle ``inj_first_i`` (armed by
  toggling bit i of ``inj_load``). ``enc_index`` is ``enc_index_in`` from Python.
* per AD5754R an **SPI receiver + LDAC model**: 24-bit frames are shifted on the falling SCLK
  edge while SYNC is low and decoded when SYNC rises (DAC data, output range and power control
  registers); the falling LDAC edge copies every input register to its DAC register. The DAC
  registers are ``dac_code`` (16 bits per channel, channel k of DAC j at ``[16(4j+k) +: 16]``),
  with ``dac_powered`` (bit per channel), ``dac_range_ok`` (bit per channel: ±10 V selected),
  and per DAC j ``dac_ldac_count_j``, ``dac_ldac_cycle_j`` (first cycle of the last LDAC pulse;
  both updated on the edge that ends that cycle), ``dac_frames_j`` and ``dac_bad_frames_j``
  (frames that were not 24 bits with R/W̄ = 0).
* with PWM outputs, a **duty measurement** per channel: ``pwm_acc_i`` (signed 32 bits) adds +1
  for every cycle ``pwm_h`` is high with ``pwm_dir`` 0 and -1 with ``pwm_dir`` 1 (sign-magnitude
  mode); the mean duty over a window is its difference divided by the window's cycles.

Cycle numbering (what Python relies on): posedge k of ``clk`` is at ``(2k + 1)·half``;
``raw_cycle`` reads r during the clock period that the posedge at ``(2r - 1)·half`` starts; the
falling edge in the middle of raw cycle r is at ``r·period``, that of cycle c at
``(c + RESET_CYCLES)·period``. Python writes its inputs at falling edges, so a value
written at ``c·period`` is "the pin level in cycle c" in the Amaranth sense (sampled by the edge
that ends cycle c). An emulator edge at cycle X means the pins hold the new level during cycle X.
"""

from __future__ import annotations

import re

from deltaservo.common.numbers import is_int
from deltaservo.hdl.top import DAC_CHANNELS

__all__ = ["TB_NAME", "RESET_CYCLES", "quadrature_pins", "half_period_ps", "render_tb_top", "comb_kick"]

#: module name of the testbench top
TB_NAME = "cosim_tb"
#: cycles with the core's ``rst`` high after time 0
RESET_CYCLES = 4


def quadrature_pins(count: int) -> tuple[int, int]:
    """(A, B) levels for an x4 count: 0 → 00, 1 → 10, 2 → 11, 3 → 01 (A leads B when counting up)."""
    q = count & 3
    return (1 if q in (1, 2) else 0), (1 if q >= 2 else 0)


def half_period_ps(clk_hz: int) -> int:
    """Half clock period in ps; ValueError unless it is a whole number of ps (timescale 1 ns/1 ps)."""
    if not is_int(clk_hz) or clk_hz <= 0:
        raise ValueError(f"clk_hz must be a positive integer, not {clk_hz!r}")
    if (10**12) % (2 * clk_hz):
        raise ValueError(f"clk_hz={clk_hz} has a half period that is not a whole number of ps")
    return 10**12 // (2 * clk_hz)


_MODULE = re.compile(r"^module\s+(\\\S+|\w+)\s*\(", re.M)
_TRIGGER = re.compile(r"^\s*reg\s+(\\\$auto\$verilog_backend\S*)\s+=\s*0;", re.M)


def _esc(name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) else f"\\{name} "


def comb_kick(core_verilog: str, top: str, instance: str = "dut") -> str:
    """Icarus-only ``initial`` block that toggles the time-0 trigger register Yosys puts into every
    module of ``core_verilog`` (``reg \\$auto$verilog_backend...$1 = 0``, read by each
    ``always @*``). Icarus 11 runs declaration initialisers before any process waits, so without
    this event those combinational blocks stay X until an input happens to change: the generated
    DAC master then sends an X frame and a stray LDAC after reset (Verilator, two-state, is
    unaffected). Each module's instance path follows from its Yosys name ``top.inst.sub``."""
    lines = []
    mods = list(_MODULE.finditer(core_verilog))
    for i, m in enumerate(mods):
        name = m.group(1).lstrip("\\")
        body = core_verilog[m.end() : mods[i + 1].start() if i + 1 < len(mods) else len(core_verilog)]
        trig = _TRIGGER.search(body)
        if trig is None or not (name == top or name.startswith(top + ".")):
            continue
        parts = [instance] + [_esc(p) for p in name.split(".")[1:]]
        lines.append(f"    {'.'.join(parts)}.{trig.group(1)} = 1'b1;")
    if not lines:
        return ""
    return "`ifndef VERILATOR\n  initial begin\n    #0.001;\n" + "\n".join(lines) + "\n  end\n`endif"


def _axis_block(i: int) -> str:
    return f"""
  // ---- encoder emulator, axis {i} ----
  input  wire signed [31:0] enc_target_{i},
  input  wire [63:0] enc_first_{i},
  input  wire [31:0] enc_spacing_{i},
  input  wire [63:0] inj_first_{i},
  input  wire [31:0] inj_len_{i},
  input  wire [31:0] inj_period_{i},
  input  wire [31:0] inj_count_{i},
  input  wire [1:0]  inj_mask_{i},
  input  wire [1:0]  enc_phase_{i},"""


def _axis_logic(i: int) -> str:
    return f"""
  // encoder emulator {i}: a new window (enc_load toggled) is taken in the same clock, so an edge
  // may fall on the cycle right after the write
  reg signed [31:0] enc_cur_{i} = 0;
  reg signed [31:0] enc_tgt_{i} = 0;
  reg [63:0] enc_next_{i} = 64'hFFFFFFFFFFFFFFFF;
  reg [31:0] enc_sp_{i} = 0;
  reg enc_tog_{i} = 0;
  wire enc_new_{i} = enc_load[{i}] != enc_tog_{i};
  wire signed [31:0] enc_t_{i} = enc_new_{i} ? enc_target_{i} : enc_tgt_{i};
  wire [63:0] enc_n_{i} = enc_new_{i} ? enc_first_{i} : enc_next_{i};
  wire [31:0] enc_s_{i} = enc_new_{i} ? enc_spacing_{i} : enc_sp_{i};
  always @(posedge clk) begin
    enc_tog_{i} <= enc_load[{i}];
    enc_tgt_{i} <= enc_t_{i};
    enc_sp_{i} <= enc_s_{i};
    if (enc_cur_{i} != enc_t_{i} && cycle + 64'd1 == enc_n_{i}) begin
      enc_cur_{i} <= enc_cur_{i} + ((enc_t_{i} > enc_cur_{i}) ? 32'sd1 : -32'sd1);
      enc_next_{i} <= enc_n_{i} + {{32'd0, enc_s_{i}}};
    end else begin
      enc_next_{i} <= enc_n_{i};
    end
  end
  // fault injector {i}
  reg [63:0] inj_at_{i} = 64'hFFFFFFFFFFFFFFFF;
  reg [31:0] inj_left_{i} = 0;
  reg [31:0] inj_on_{i} = 0;
  reg inj_tog_{i} = 0;
  wire inj_new_{i} = inj_load[{i}] != inj_tog_{i};
  always @(posedge clk) begin
    inj_tog_{i} <= inj_load[{i}];
    if (inj_new_{i}) begin
      inj_at_{i} <= inj_first_{i};
      inj_left_{i} <= inj_count_{i};
      inj_on_{i} <= 0;
    end else if (inj_left_{i} != 0 && cycle + 64'd1 == inj_at_{i}) begin
      inj_on_{i} <= inj_len_{i};
      inj_at_{i} <= inj_at_{i} + {{32'd0, inj_period_{i}}};
      inj_left_{i} <= inj_left_{i} - 1;
    end else if (inj_on_{i} != 0) begin
      inj_on_{i} <= inj_on_{i} - 1;
    end
  end
  wire [1:0] inj_x_{i} = (inj_on_{i} != 0) ? inj_mask_{i} : 2'b00;
  wire [1:0] enc_q_{i} = enc_cur_{i}[1:0] + enc_phase_{i};
  assign enc_a[{i}] = (enc_q_{i}[1] ^ enc_q_{i}[0]) ^ inj_x_{i}[0];
  assign enc_b[{i}] = enc_q_{i}[1] ^ inj_x_{i}[1];
  wire signed [31:0] enc_count_{i} = enc_cur_{i};"""


def _dac_logic(j: int, n_ch: int) -> str:
    ch = range(4)
    init = " ".join(f"din_{j}_{k} = 0; dout_{j}_{k} = 0;" for k in ch)
    regs = "\n".join(f"  reg [15:0] din_{j}_{k}, dout_{j}_{k};" for k in ch)
    all_data = " ".join(f"din_{j}_{k} <= dsh_{j}[15:0];" for k in ch)
    one_data = "\n".join(f"                  3'd{k}: din_{j}_{k} <= dsh_{j}[15:0];" for k in ch)
    ldac = " ".join(f"dout_{j}_{k} <= din_{j}_{k};" for k in ch)
    lines = [
        f"""
  // AD5754R receiver {j}: clocked sampling of the core's registered SPI pins (they all change on
  // posedges), so a frame bit is the SDIN level in the cycle SCLK reads low for the first time
{regs}
  initial begin {init} end
  reg [23:0] dsh_{j} = 0;
  reg [5:0] dbits_{j} = 0;
  reg dsclk_d_{j} = 1;
  reg dsync_d_{j} = 1;
  reg dldac_d_{j} = 1;
  reg [3:0] dpow_{j} = 0;
  reg [3:0] drange_{j} = 0;
  reg [31:0] dac_frames_{j} = 0;
  reg [31:0] dac_bad_frames_{j} = 0;
  reg [31:0] dac_ldac_count_{j} = 0;
  reg [63:0] dac_ldac_cycle_{j} = 0;
  always @(posedge clk) begin
    dsclk_d_{j} <= dac_sclk[{j}];
    dsync_d_{j} <= dac_sync_n[{j}];
    dldac_d_{j} <= dac_ldac_n[{j}];
    if (dldac_d_{j} && !dac_ldac_n[{j}]) begin
      dac_ldac_count_{j} <= dac_ldac_count_{j} + 1;
      dac_ldac_cycle_{j} <= cycle;
    end
    if (dsync_d_{j} && !dac_sync_n[{j}]) dbits_{j} <= 0;
    else if (!dac_sync_n[{j}] && dsclk_d_{j} && !dac_sclk[{j}]) begin
      dsh_{j} <= {{dsh_{j}[22:0], dac_sdin[{j}]}};
      dbits_{j} <= dbits_{j} + 1;
    end
    if (!dsync_d_{j} && dac_sync_n[{j}]) begin
      dac_frames_{j} <= dac_frames_{j} + 1;
      if (dbits_{j} != 24 || dsh_{j}[23] != 1'b0) dac_bad_frames_{j} <= dac_bad_frames_{j} + 1;
      else case (dsh_{j}[21:19])
        3'b000: if (dsh_{j}[18:16] == 3'b100) begin {all_data} end
                else case (dsh_{j}[18:16])
{one_data}
                  default: ;
                endcase
        3'b001: if (dsh_{j}[18:16] == 3'b100) drange_{j} <= {{4{{dsh_{j}[2:0] == 3'b100}}}};
                else if (dsh_{j}[18:16] < 3'd4) drange_{j}[dsh_{j}[17:16]] <= (dsh_{j}[2:0] == 3'b100);
        3'b010: if (dsh_{j}[18:16] == 3'b000) dpow_{j} <= dsh_{j}[3:0];
        default: ;
      endcase
    end
  end
  // LDAC: its falling edge updates every DAC register at once (asynchronous, as on the chip), so
  // the codes read in the middle of cycle c include an LDAC that began in cycle c
  always @(negedge dac_ldac_n[{j}]) begin {ldac} end"""
    ]
    for k in range(n_ch):
        c = j * DAC_CHANNELS + k
        lines.append(f"  assign dac_code[{16 * c + 15}:{16 * c}] = dout_{j}_{k};")
        lines.append(f"  assign dac_powered[{c}] = dpow_{j}[{k}];")
        lines.append(f"  assign dac_range_ok[{c}] = drange_{j}[{k}];")
    return "\n".join(lines)


def _pwm_logic(i: int) -> str:
    return f"""
  reg signed [31:0] pwm_acc_{i} = 0;
  always @(posedge clk) if (pwm_h[{i}]) pwm_acc_{i} <= pwm_acc_{i} + (pwm_dir[{i}] ? -32'sd1 : 32'sd1);"""


def render_tb_top(
    n_axes: int,
    clk_hz: int,
    has_dac: bool,
    has_pwm: bool,
    addr_width: int,
    dut_name: str = "deltaservo_top",
    core_verilog: str | None = None,
    naive: bool = False,
) -> str:
    """Verilog text of :data:`TB_NAME` around the core module ``dut_name`` of one build
    (``core_verilog``, if given, adds the Icarus :func:`comb_kick` for it).

    ``naive`` renders the benchmark's reference set-up instead: ``clk`` and the encoder pins
    (``enc_a_in``, ``enc_b_in``, bit per axis) are inputs driven from Python, with no encoder
    emulator and no fault injector; everything else (reset, cycle counter, DAC receiver, PWM
    accumulators) is the same."""
    half_ps = half_period_ps(clk_hz)
    n_dacs = -(-n_axes // DAC_CHANNELS) if has_dac else 0
    ports = [
        f"  input  wire [{addr_width - 1}:0] bus_adr,",
        "  input  wire [31:0] bus_dat_w,",
        "  input  wire [3:0]  bus_sel,",
        "  input  wire bus_cyc,",
        "  input  wire bus_stb,",
        "  input  wire bus_we,",
        "  input  wire estop_n,",
        f"  input  wire [{n_axes - 1}:0] enc_index_in,",
    ]
    if naive:
        ports += [
            "  input  wire clk,",
            f"  input  wire [{n_axes - 1}:0] enc_a_in,",
            f"  input  wire [{n_axes - 1}:0] enc_b_in,",
        ]
    else:
        ports += [f"  input  wire [{n_axes - 1}:0] enc_load,", f"  input  wire [{n_axes - 1}:0] inj_load,"]
        ports += [_axis_block(i) for i in range(n_axes)]
    ports.append("  output wire [31:0] bus_dat_r,")
    ports.append("  output wire bus_ack,")
    ports.append("  output wire irq,")
    ports.append("  output wire drive_enable")
    body = [
        f"""// {TB_NAME}: co-simulation testbench top generated by deltaservo.sim.cosim.tb_top; do not edit.
// clock {clk_hz} Hz (half period {half_ps} ps), {n_axes} axes, dac={int(has_dac)}, pwm={int(has_pwm)}{
            ", naive: clock and encoder pins driven from Python" if naive else ""
        }
module {TB_NAME} (""",
        "\n".join(ports),
        ");",
        (
            ""
            if naive
            else f"""
  reg clk = 0;
  always #({half_ps / 1000:.3f}) clk = ~clk;"""
        )
        + f"""
  reg [63:0] raw_cycle = 0;
  always @(posedge clk) raw_cycle <= raw_cycle + 64'd1;
  wire rst = raw_cycle < {RESET_CYCLES};
  // FPGA cycle numbering of the time base: 0 = first cycle after reset
  wire [63:0] cycle = raw_cycle - {RESET_CYCLES};
  wire [{n_axes - 1}:0] enc_a, enc_b;
  // the core's drive enable pin is active low; the harness reads the enable level
  wire drive_enable_n;
  assign drive_enable = ~drive_enable_n;""",
    ]
    if has_dac:
        body.append(f"""  wire [{n_dacs - 1}:0] dac_sclk, dac_sdin, dac_sync_n, dac_ldac_n;
  wire [{16 * n_axes - 1}:0] dac_code;
  wire [{n_axes - 1}:0] dac_powered, dac_range_ok;
""")
    if has_pwm:
        body.append(f"  wire [{n_axes - 1}:0] pwm_h, pwm_l, pwm_dir;")
    conns = [
        ".clk(clk)",
        ".rst(rst)",
        ".bus__adr(bus_adr)",
        ".bus__dat_w(bus_dat_w)",
        ".bus__sel(bus_sel)",
        ".bus__cyc(bus_cyc)",
        ".bus__stb(bus_stb)",
        ".bus__we(bus_we)",
        ".bus__dat_r(bus_dat_r)",
        ".bus__ack(bus_ack)",
        ".enc_a(enc_a)",
        ".enc_b(enc_b)",
        ".enc_index(enc_index_in)",
        ".estop_n(estop_n)",
        ".drive_enable_n(drive_enable_n)",
        ".irq(irq)",
    ]
    if has_dac:
        conns += [
            ".dac_sclk(dac_sclk)",
            ".dac_sdin(dac_sdin)",
            ".dac_sync_n(dac_sync_n)",
            ".dac_ldac_n(dac_ldac_n)",
        ]
    if has_pwm:
        conns += [".pwm_h(pwm_h)", ".pwm_l(pwm_l)", ".pwm_dir(pwm_dir)"]
    body.append(f"  {dut_name} dut (\n    " + ",\n    ".join(conns) + "\n  );")
    if naive:
        body.append("  assign enc_a = enc_a_in;\n  assign enc_b = enc_b_in;")
    else:
        body += [_axis_logic(i) for i in range(n_axes)]
    if has_dac:
        for j in range(n_dacs):
            body.append(_dac_logic(j, min(DAC_CHANNELS, n_axes - j * DAC_CHANNELS)))
    if has_pwm:
        body += [_pwm_logic(i) for i in range(n_axes)]
    if core_verilog is not None:
        body.append(comb_kick(core_verilog, dut_name))
    body.append("endmodule\n")
    return "\n".join(body)
