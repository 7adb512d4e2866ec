"""Test-only helper: drive an Amaranth component clock by clock and record what it shows.

Each cycle: apply ``stimulus(cycle) -> {port name: value}`` (a list or tuple sets an array port
element by element), record ``record(ctx)`` (outputs as seen in that cycle, after its inputs and
before its clock edge), then tick.
"""

from amaranth.sim import Simulator

__all__ = ["run_trace", "set_inputs", "sample"]


def set_inputs(ctx, dut, inputs):
    for name, value in inputs.items():
        port = getattr(dut, name)
        if isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                ctx.set(port[i], v)
        else:
            ctx.set(port, value)


def sample(ctx, dut, names):
    return {name: ctx.get(getattr(dut, name)) for name in names}


def run_trace(dut, n_cycles, stimulus, record, clock_period_s=1e-6):
    """The per-cycle records of ``n_cycles`` clocks of ``dut`` under ``stimulus``."""
    trace = []

    async def testbench(ctx):
        for cycle in range(n_cycles):
            set_inputs(ctx, dut, stimulus(cycle))
            trace.append(record(ctx))
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(clock_period_s)
    sim.add_testbench(testbench)
    sim.run()
    return trace
