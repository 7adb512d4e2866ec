"""Co-simulation waves: what to trace (scope), when (time window), and a GTKWave save file.

A :class:`WavesOptions` travels from ``deltaservo cosim --waves-scope/--waves-from-ms/--waves-to-ms``
through :func:`~deltaservo.sim.cosim.closed_loop.run_cosim` to :meth:`Build.run
<deltaservo.sim.cosim.build.Build.run>`, which hands it to the simulator at run time (one waves
build per simulator serves every scope and window):

* Icarus: the build adds :func:`icarus_dump_module` (module ``cosim_waves``, a second root) in place
  of cocotb's ``$dumpvars(0, ...)`` module; it reads ``+waves_*`` plusargs (:func:`icarus_plusargs`),
  waits until the window opens, calls ``$dumpvars`` for the scope and ``$dumpoff`` when it closes
  (FST/VCD then mark every signal ``x`` at the window's end).
* Verilator: the build compiles :func:`verilator_main`, cocotb's ``verilator.cpp`` with two hooks:
  ``--waves-dumpvars LEVEL:SCOPE`` (``VerilatedFstC::dumpvars``, before the trace opens) and
  ``--waves-window-ps FROM:TO`` (``dump()`` only inside the window, nothing written outside it).

Scopes (:data:`SCOPES`): ``top`` = the testbench top ``cosim_tb`` only (its ports and pins, the
encoder emulators, the DAC receivers' registers, the PWM duty accumulators); ``axis`` = that plus
the core's per-axis and output blocks (:func:`axis_instances`: decoders, command, time base,
safety, DAC master, PWM), without the register bank and the core top's glue; ``all`` = everything;
an integer N = ``$dumpvars(N, cosim_tb)`` (1 = ``top``). Measured cost per scope: docs/cosim.md, "Waves".
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "SCOPES",
    "AXIS_BLOCKS",
    "WavesOptions",
    "parse_scope",
    "axis_instances",
    "icarus_dump_module",
    "icarus_plusargs",
    "verilator_args",
    "verilator_main",
    "write_gtkw",
    "GTKW_FILE",
]

#: named scopes (``--waves-scope``); an integer depth is also accepted
SCOPES = ("top", "axis", "all")
#: instance-name prefixes of the core's blocks the ``axis`` scope adds (the rest: the register
#: bank, whose bus plumbing is most of the design's signals)
AXIS_BLOCKS = ("quadrature", "command", "timebase", "safety", "dac", "pwm")
#: the save file written beside the waves
GTKW_FILE = "waves.gtkw"
#: Verilog names of the testbench top and the core instance in it (sim/cosim/tb_top.py)
_TB = "cosim_tb"
_DUT = "dut"


@dataclass(frozen=True)
class WavesOptions:
    """What a waves run traces: ``scope`` (one of :data:`SCOPES` or a depth ≥ 1) and the window
    ``from_s`` .. ``to_s`` in simulated seconds from time 0 of the simulation (``None``: the start,
    the end). Times are checked against the run by :meth:`check_window`. ``file``: the dump's
    name in the run folder; ``.vcd`` writes VCD (Icarus only; the tests read it with pyvcd)."""

    scope: str | int = "all"
    from_s: float | None = None
    to_s: float | None = None
    file: str = "waves.fst"

    def __post_init__(self):
        parse_scope(self.scope)  # ValueError naming the scope
        for name in ("from_s", "to_s"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and v >= 0):
                raise ValueError(f"waves {name} must be a time >= 0 s, not {v!r}")
        if Path(self.file).suffix not in (".fst", ".vcd") or Path(self.file).name != self.file:
            raise ValueError(f"waves file must be a name ending in .fst or .vcd, not {self.file!r}")
        if self.from_s is not None and self.to_s is not None and not self.from_s < self.to_s:
            raise ValueError(f"waves from_s ({self.from_s:g}) must be before to_s ({self.to_s:g})")

    def check_window(self, run_s: float, from_label="from_s", to_label="to_s", scale=1.0) -> None:
        """ValueError (naming ``from_label``/``to_label``, values shown × ``scale``) unless the
        window lies inside a run of ``run_s`` simulated seconds."""
        for label, v in ((from_label, self.from_s), (to_label, self.to_s)):
            if v is not None and v > run_s:
                raise ValueError(f"{label} {v * scale:g} lies after the end of the run ({run_s * scale:g})")
        if self.from_s is not None and self.from_s >= run_s:
            raise ValueError(f"{from_label} {self.from_s * scale:g} must lie before the end of the run")


def parse_scope(scope) -> str | int:
    """``"top"``, ``"axis"``, ``"all"`` or a depth ≥ 1 (an int, or its decimal text); ValueError otherwise."""
    if isinstance(scope, str) and scope in SCOPES:
        return scope
    if isinstance(scope, str) and scope.isdigit():
        scope = int(scope)
    if isinstance(scope, int) and not isinstance(scope, bool) and scope >= 1:
        return scope
    raise ValueError(f"waves scope must be one of {', '.join(SCOPES)} or a depth >= 1, not {scope!r}")


_TOP_INSTANCE = re.compile(r"^  (\\\S+|\w+)\s+(\\\S+ |\w+)\s*\(\s*$", re.M)


def _top_module(core_verilog: str, top: str) -> str:
    m = re.search(rf"^module {re.escape(top)}\(.*?^endmodule", core_verilog, re.M | re.S)
    if m is None:
        raise ValueError(f"module {top} not found in the core's Verilog")
    return m.group(0)


def axis_instances(core_verilog: str, top: str = "deltaservo_top") -> list[str]:
    """Instance names (escapes removed, e.g. ``quadrature0``, ``command$194``) of the core top's
    blocks that the ``axis`` scope traces: those whose name starts with one of :data:`AXIS_BLOCKS`,
    in the order of the Verilog."""
    names = [m.group(2).strip().lstrip("\\") for m in _TOP_INSTANCE.finditer(_top_module(core_verilog, top))]
    return [n for n in names if n.startswith(AXIS_BLOCKS)]


def _vlog_name(name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) else f"\\{name} "


def icarus_dump_module(core_verilog: str, top: str = "deltaservo_top") -> str:
    """Verilog of ``cosim_waves``, the Icarus waves root: nothing unless ``+dumpfile_path=FILE``;
    then ``$dumpfile``, a wait until ``+waves_from_ps=T`` (default 0), ``$dumpvars`` of the scope
    (``+waves_axis``: depth 1 of ``cosim_tb`` and every :func:`axis_instances` block whole, else
    ``+waves_depth=N``, 0 = all) and ``$dumpoff`` at ``+waves_to_ps=T`` if given. Delays are in
    ns (the build's timescale 1 ns / 1 ps)."""
    blocks = "\n".join(
        f"        $dumpvars(0, {_TB}.{_DUT}.{_vlog_name(n)});" for n in axis_instances(core_verilog, top)
    )
    return f"""// cosim_waves: waves control generated by deltaservo.sim.cosim.waves; do not edit.
module cosim_waves();
  string dumpfile_path;
  reg [63:0] from_ps = 0;
  reg [63:0] to_ps = 0;
  integer depth = 0;
  initial begin
    if ($value$plusargs("dumpfile_path=%s", dumpfile_path)) begin
      $dumpfile(dumpfile_path);
      if (!$value$plusargs("waves_from_ps=%d", from_ps)) from_ps = 0;
      if (!$value$plusargs("waves_depth=%d", depth)) depth = 0;
      if (from_ps != 0) #(from_ps / 1000.0);
      if ($test$plusargs("waves_axis")) begin
        $dumpvars(1, {_TB});
{blocks}
      end else begin
        $dumpvars(depth, {_TB});
      end
      if ($value$plusargs("waves_to_ps=%d", to_ps)) begin
        #((to_ps - from_ps) / 1000.0);
        $dumpoff;
      end
    end
  end
endmodule
"""


def _ps(t_s: float) -> int:
    return round(t_s * 1e12)


def icarus_plusargs(opts: WavesOptions) -> list[str]:
    """The ``+waves_*`` plusargs of :func:`icarus_dump_module` for ``opts``."""
    scope = parse_scope(opts.scope)
    args = ["+waves_axis"] if scope == "axis" else [f"+waves_depth={_depth(scope)}"]
    if opts.from_s:
        args.append(f"+waves_from_ps={_ps(opts.from_s)}")
    if opts.to_s is not None:
        args.append(f"+waves_to_ps={_ps(opts.to_s)}")
    return args


def _depth(scope) -> int:
    return {"top": 1, "all": 0}.get(scope, scope)


def verilator_args(opts: WavesOptions, instances: list[str]) -> list[str]:
    """Arguments of the :func:`verilator_main` binary for ``opts``; ``instances``: the ``axis``
    scope's blocks (:func:`axis_instances`). Verilator's ``dumpvars`` level counts the levels
    below the scope (1 = its own signals); level 0 would mean the whole design, so a whole
    subtree is level 99."""
    scope = parse_scope(opts.scope)
    if scope == "axis":
        items = [f"1:{_TB}"] + [f"99:{_TB}.{_DUT}.{n}" for n in instances]
    elif scope == "all":
        items = []
    else:
        items = [f"{_depth(scope)}:{_TB}"]
    args = []
    for it in items:
        args += ["--waves-dumpvars", it]
    if opts.from_s or opts.to_s is not None:
        to_ps = _ps(opts.to_s) if opts.to_s is not None else 2**64 - 1
        args += ["--waves-window-ps", f"{_ps(opts.from_s or 0.0)}:{to_ps}"]
    return args


_HOOKS = (
    # argument parsing: next to cocotb's --trace-file
    (
        '        } else if (arg == "--trace-file") {',
        """        } else if (arg == "--waves-dumpvars" && i + 1 < argc) {
            std::string item = argv[++i];
            size_t colon = item.find(':');
            waves_dumpvars.emplace_back(std::stoi(item.substr(0, colon)), item.substr(colon + 1));
        } else if (arg == "--waves-window-ps" && i + 1 < argc) {
            std::string item = argv[++i];
            size_t colon = item.find(':');
            waves_from_ps = std::stoull(item.substr(0, colon));
            waves_to_ps = std::stoull(item.substr(colon + 1));
""",
    ),
    # scope: dumpvars() before the trace is declared
    (
        "        top->trace(tfp, 99);",
        "        for (auto& dv : waves_dumpvars) tfp->dumpvars(dv.first, dv.second);\n",
    ),
    # window: dump only inside it
    (
        "            tfp->dump(main_time);",
        "            if (main_time >= waves_from_ps && main_time <= waves_to_ps)\n",
    ),
    # state, before main
    (
        "int main(int argc, char **argv) {",
        (
            "#include <vector>\n"
            "static std::vector<std::pair<int, std::string>> waves_dumpvars;\n"
            "static vluint64_t waves_from_ps = 0, waves_to_ps = ~0ULL;\n\n"
        ),
    ),
)


def verilator_main(cocotb_main: str) -> str:
    """cocotb's Verilator ``main`` (the text of ``share/lib/verilator/verilator.cpp``) with the
    waves hooks inserted before four anchor lines; ValueError naming a missing anchor (a cocotb
    version whose ``main`` differs)."""
    text = cocotb_main
    for anchor, insert in _HOOKS:
        if text.count(anchor) != 1:
            raise ValueError(f"cocotb's verilator.cpp changed: anchor {anchor.strip()!r} not found once")
        text = text.replace(anchor, insert + anchor)
    return text


def _signal(*parts: str) -> str:
    return ".".join(parts)


def write_gtkw(path, dump_path, regmap, instances: list[str], scope="all") -> Path:
    """Write a GTKWave save file ``path`` that opens ``dump_path`` with, per axis, a group of the
    signals that tell its story: the sample strobe, the decoder's position and edge age, the
    applied command, the output (DAC code, or PWM high/low/direction and duty accumulator) and the
    safe / drive-enable pair. Signal names come from the build (``regmap``: axes and outputs) and
    the core's instance names (``instances``, :func:`axis_instances`); signals outside ``scope``
    (:data:`SCOPES`: ``top`` keeps the testbench's own) are left out."""
    from vcd.gtkw import GTKWSave

    from deltaservo.hdl.top import DAC_CHANNELS

    scope = parse_scope(scope)
    core = scope == "all" or scope == "axis" or (isinstance(scope, int) and scope >= 3)
    inst = {n.rstrip("0123456789") if n.startswith("quadrature") else n.split("$")[0]: n for n in instances}
    tb = _TB
    dut = _signal(tb, _DUT)
    path = Path(path)
    with open(path, "w") as f:
        save = GTKWSave(f)
        save.comment(f"deltaservo co-simulation waves ({regmap.n_axes} axes, {regmap.output}), scope {scope}")
        save.dumpfile(str(Path(dump_path).name), abspath=False)
        with save.group("clock and time base"):
            save.trace(_signal(tb, "clk"))
            save.trace(_signal(tb, "cycle"), datafmt="dec")
            if core and "timebase" in inst:
                save.trace(_signal(dut, inst["timebase"], "strobe"))
            save.trace(_signal(tb, "irq"))
        for i in range(regmap.n_axes):
            with save.group(f"axis {i}"):
                if core and "timebase" in inst:
                    save.trace(_signal(dut, inst["timebase"], "strobe"), alias="strobe")
                save.trace(_signal(tb, f"enc_count_{i}"), alias=f"encoder count {i}", datafmt="dec")
                q = f"quadrature{i}"
                if core and q in instances:
                    save.trace(_signal(dut, q, "position"), alias=f"position {i}", datafmt="dec")
                    save.trace(_signal(dut, q, "edge_age_cycles"), alias=f"edge age {i}", datafmt="dec")
                if core and "command" in inst:
                    active = _signal(dut, inst["command"], "active")
                    with save.trace_bits(active, alias=f"command {i}", datafmt="dec"):
                        for bit in range(16 * i + 15, 16 * i - 1, -1):
                            save.trace_bit(bit, active)
                if regmap.has_dac:
                    j, k = divmod(i, DAC_CHANNELS)
                    save.trace(_signal(tb, f"dout_{j}_{k}"), alias=f"DAC code {i}", datafmt="hex")
                if regmap.has_pwm:
                    for pin in ("pwm_h", "pwm_l", "pwm_dir"):
                        save.trace(f"{_signal(tb, pin)}[{i}]", alias=f"{pin} {i}")
                    save.trace(_signal(tb, f"pwm_acc_{i}"), alias=f"PWM duty acc {i}", datafmt="dec")
                if core and "safety" in inst:
                    save.trace(_signal(dut, inst["safety"], "safe"), alias="safe")
                save.trace(_signal(tb, "drive_enable"), alias="drive enable")
    return path
