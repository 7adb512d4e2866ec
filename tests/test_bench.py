"""The benchmark scripts still drive the current APIs (their figures are in docs/performance.md)."""

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fpga_model_benchmark_workload_runs_every_period_with_its_bus_traffic():
    bench = _load("bench_fpga_model")
    _, n_edges, model = bench.run(0.02, 2e4)
    assert n_edges > 0
    # the power-up sequence's 0 V load (all codes 0, before the first strobe's update), then one
    # DAC update per 1 kHz period
    first, *periodic = model.dac_updates
    assert first.codes == (0, 0, 0) and first.ldac_cycle < periodic[0].start_cycle
    assert len(periodic) == 20


def _step(kind, delay, to_cell, to_port, from_port="O"):
    return {
        "type": kind,
        "delay": delay,
        "from": {"cell": "x", "port": from_port},
        "to": {"cell": to_cell, "port": to_port},
    }


def test_timing_groups_are_per_register_worst_first_with_late_bit_counts_and_no_pin_paths():
    bench = _load("fpga_timing")
    clk = "posedge clk"
    report = {
        "detailed_net_timings": [
            {
                "net": "n1",
                "event": clk,
                "endpoints": [
                    {
                        "cell": "core.pos_SB_DFFSR_Q_3_DFFLC",
                        "port": "I0",
                        "delay": [19.0, 19.5],
                        "event": clk,
                    },
                    {
                        "cell": "core.pos_SB_DFFSR_Q_4_DFFLC",
                        "port": "I0",
                        "delay": [18.2, 18.1],
                        "event": clk,
                    },
                    {"cell": "core.fast$abc$12", "port": "I1", "delay": [5.0, 5.0], "event": clk},
                ],
            },
            {
                "net": "n2",
                "event": clk,
                "endpoints": [
                    {"cell": "core.dac.sclk_SB_DFFESR_Q", "port": "CEN", "delay": [20.1, 20.0], "event": clk}
                ],
            },
            {
                "net": "rst",
                "event": "<async>",
                "endpoints": [  # from an input pin: not listed
                    {"cell": "core.dac.sclk_SB_DFFESR_Q", "port": "SR", "delay": [25.0, 25.0], "event": clk}
                ],
            },
        ]
    }
    assert bench.late_groups(report, 18.0) == [
        (20.1, 1, "core.dac.sclk", "CEN", "n2"),
        (19.5, 2, "core.pos", "I0", "n1"),
    ]


def test_timing_critical_path_folds_carry_hops_into_one_line():
    bench = _load("fpga_timing")
    path = [
        _step("clk-to-q", 1.4, "a", "O"),
        _step("routing", 2.0, "c0", "I1"),
        _step("logic", 0.6, "c0", "COUT", from_port="I1"),
    ]
    path += [_step("logic", 0.3, f"c{k}", "COUT", from_port="CIN") for k in range(1, 4)]
    path += [_step("routing", 1.2, "q", "I3", from_port="COUT"), _step("setup", 0.8, "q", "I3")]
    lines = bench.critical_path_lines({"critical_paths": [{"path": path}]})
    assert len(lines) == 6
    assert "3 carry steps" in lines[3]
    assert lines[-1].endswith("(at 6.90 ns)")
