"""Fault scenarios for the closed loop (``run_cosim(..., fault={...})``), as hooks of
:func:`deltaservo.sim.cosim.closed_loop.closed_loop`.

``{"kind": "stop", "after_strobes": k}``
    The firmware serves the interrupts of strobes 0 .. k-1, then stops (a crashed DSP): the
    watchdog trips after WATCHDOG_STROBES empty periods, the outputs go safe (DAC 0 V code,
    ``drive_enable`` low) and the plant gets 0 V (it coasts, braked by back-EMF and friction).
    The model backend's ``stop_after_strobes`` is the same scenario.
``{"kind": "estop", "cycle": c}``
    The e-stop pin goes low (pressed) in cycle ``c`` and stays low; ``estop_safe_cycle`` in the
    record is the first cycle ``drive_enable`` read low at a plant boundary.
"""

from __future__ import annotations

__all__ = ["FaultError", "make_hooks", "FAULT_KINDS"]

FAULT_KINDS = ("stop", "estop")


class FaultError(ValueError):
    """A bad fault scenario (one-line message)."""


class _Stop:
    def __init__(self, after_strobes: int):
        self.after = after_strobes

    def skip_interrupt(self, k: int) -> bool:
        return k >= self.after


class _Estop:
    def __init__(self, cycle: int):
        self.cycle = cycle
        self.pressed = False
        self.safe_boundary = None

    def on_boundary(self, n, ctx):
        tb, tbase = ctx["tb"], ctx["timebase"]
        t_n = tbase.boundary_cycle(n)
        if not self.pressed and t_n + tbase.cycles_per_plant_step > self.cycle:
            # press in its cycle: Python must be woken there, between boundaries
            import cocotb

            async def press():
                await tb.wait_cycle(self.cycle)
                tb.set_estop(True)
            cocotb.start_soon(press())
            self.pressed = True
        if self.pressed and self.safe_boundary is None and not tb.drive_enable():
            self.safe_boundary = n

    def finish(self, ctx):
        return {"estop_cycle": self.cycle, "estop_safe_boundary": self.safe_boundary}


def make_hooks(fault: dict):
    """The hooks object of a fault description (see the module docstring)."""
    kind = fault.get("kind")
    if kind == "stop":
        k = fault.get("after_strobes")
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise FaultError(f"after_strobes must be an integer >= 0, not {k!r}")
        return _Stop(k)
    if kind == "estop":
        c = fault.get("cycle")
        if isinstance(c, bool) or not isinstance(c, int) or c < 0:
            raise FaultError(f"cycle must be an integer >= 0, not {c!r}")
        return _Estop(c)
    raise FaultError(f"unknown fault kind {kind!r}; choose from {', '.join(FAULT_KINDS)}")
