"""Fault scenarios for the closed loop (``run_cosim(..., fault={...})``), as
:class:`~deltaservo.sim.bittrue.LoopHooks` of :func:`deltaservo.sim.cosim.closed_loop.closed_loop`,
and the same scenarios for the model backend (:class:`ScenarioModelPort`), so both loops can be
compared sample for sample under a fault.

``{"kind": "stop", "after_strobes": k}``
    The firmware serves the interrupts of strobes 0 .. k-1, then stops (a crashed DSP): the
    watchdog trips after WATCHDOG_STROBES empty periods, the outputs go safe (DAC 0 V code,
    ``drive_enable`` low) and the plant gets 0 V (it coasts, braked by back-EMF and friction).
    The model backend's ``stop_after_strobes`` is the same scenario (the same hooks,
    :class:`~deltaservo.sim.bittrue.StopAfterStrobes`).
``{"kind": "estop", "cycle": c}``
    The e-stop pin goes low (pressed) in cycle ``c`` and stays low; ``estop_safe_boundary`` in the
    record (``meta.fault_record``) is the first plant boundary ``drive_enable`` read low.
``{"kind": "scenario", "actions": [...]}``
    Timed actions, each at a cycle counted from t0 (the first strobe, boundary 0), in any order:

    * ``{"op": "estop", "cycle": c, "pressed": true|false}``: the e-stop pin level from cycle c;
    * ``{"op": "read", "cycle": c, "address": a}`` / ``{"op": "write", "cycle": c, "address": a,
      "value": v}``: one extra Wishbone access issued in cycle c (a rogue master, or a
      maintenance access of the firmware); the cycle must not collide with the interrupt's
      accesses (c and c + 1 occupy the bus);
    * ``{"op": "inject", "axis": i, "cycle": c, "length_cycles": L, "mask": m, "count": n,
      "period_cycles": p}``: XOR ``m`` (bit 0 = A, bit 1 = B) onto the encoder pins of axis i
      for L cycles from cycle c, n times every p cycles (the testbench's injector; one burst per
      axis at a time, c >= :data:`INJECT_LEAD_CYCLES`);
    * ``{"op": "probe", "cycle": c}``: record the ``drive_enable`` pin in cycle c.

    The record's (``meta.fault_record``) ``scenario_reads`` lists ``[cycle, address, value]`` of
    every read action, ``scenario_probes`` ``[cycle, drive_enable]`` of every probe.
"""

from __future__ import annotations

from deltaservo.common.numbers import require_int
from deltaservo.hdl.regmap import BUS_ACCESS_CYCLES
from deltaservo.sim.bittrue import LoopHooks, StopAfterStrobes

__all__ = [
    "FaultError",
    "make_hooks",
    "FAULT_KINDS",
    "ACTION_OPS",
    "INJECT_LEAD_CYCLES",
    "check_actions",
    "ScenarioModelPort",
]

FAULT_KINDS = ("stop", "estop", "scenario")
ACTION_OPS = ("estop", "read", "write", "inject", "probe")
#: cycles before an injection's first cycle at which the cocotb side arms the injector
INJECT_LEAD_CYCLES = 4


class FaultError(ValueError):
    """A bad fault scenario (one-line message)."""


def _int(name, v, least=0):
    return require_int(name, v, least, error=FaultError)


def check_actions(actions) -> list[dict]:
    """Validated scenario actions sorted by cycle (see the module docstring)."""
    if not isinstance(actions, (list, tuple)):
        raise FaultError(f"actions must be a list, not {actions!r}")
    out = []
    bursts = {}
    for a in actions:
        op = a.get("op") if isinstance(a, dict) else None
        if op not in ACTION_OPS:
            raise FaultError(f"action op must be one of {', '.join(ACTION_OPS)}, not {op!r}")
        _int(f"{op} cycle", a.get("cycle"), INJECT_LEAD_CYCLES if op == "inject" else 0)
        if op in ("read", "write"):
            _int(f"{op} address", a.get("address"))
        if op == "write":
            _int("write value", a.get("value"))
        if op == "estop" and not isinstance(a.get("pressed"), bool):
            raise FaultError(f"estop pressed must be true or false, not {a.get('pressed')!r}")
        if op == "inject":
            _int("inject axis", a.get("axis"))
            length = _int("inject length_cycles", a.get("length_cycles"), 1)
            count = _int("inject count", a.get("count", 1), 1)
            period = _int("inject period_cycles", a.get("period_cycles", 0))
            if a.get("mask") not in (1, 2, 3):
                raise FaultError(f"inject mask must be 1 (A), 2 (B) or 3 (both), not {a.get('mask')!r}")
            if count > 1 and period <= length:
                raise FaultError(f"inject period_cycles must exceed length_cycles={length}, not {period}")
            end = a["cycle"] + (count - 1) * period + length
            prev = bursts.get(a["axis"], [])
            for s, e in prev:
                if a["cycle"] - INJECT_LEAD_CYCLES < e and s < end:
                    raise FaultError(f"inject bursts on axis {a['axis']} overlap at cycle {a['cycle']}")
            bursts.setdefault(a["axis"], []).append((a["cycle"], end))
        out.append(dict(a))
    bus = sorted(a["cycle"] for a in out if a["op"] in ("read", "write"))
    for c0, c1 in zip(bus, bus[1:]):
        if c1 < c0 + BUS_ACCESS_CYCLES:
            raise FaultError(
                f"bus actions at cycles {c0} and {c1} are less than {BUS_ACCESS_CYCLES} cycles apart"
            )
    return sorted(out, key=lambda a: a["cycle"] - (INJECT_LEAD_CYCLES if a["op"] == "inject" else 0))


def pulse_edges(action) -> list[tuple[int, int]]:
    """``(cycle, xor_mask)`` changes of one inject action: the XOR from that cycle on."""
    out = []
    for i in range(action.get("count", 1)):
        s = action["cycle"] + i * action.get("period_cycles", 0)
        out += [(s, action["mask"]), (s + action["length_cycles"], 0)]
    return out


# --- cocotb side ---------------------------------------------------------------------------------
class _Estop(LoopHooks):
    def __init__(self, cycle: int):
        self.cycle = cycle
        self.pressed = False
        self.safe_boundary = None

    def on_boundary(self, n, ctx):
        tb, tbase = ctx.tb, ctx.timebase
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


class _Scenario(LoopHooks):
    """Runs the timed actions in one cocotb task started at boundary 0."""

    def __init__(self, actions):
        self.actions = check_actions(actions)
        self.reads = []
        self.probes = []
        self.task = None
        self.error = None

    def on_boundary(self, n, ctx):
        if n == 0 and self.task is None:
            import cocotb

            # pins and bus in two tasks: a probe may fall inside a bus access's two cycles
            pins = [a for a in self.actions if a["op"] in ("estop", "inject", "probe")]
            bus = [a for a in self.actions if a["op"] in ("read", "write")]
            self.task = [
                cocotb.start_soon(self._guard(self._pins(ctx, pins))),
                cocotb.start_soon(self._guard(self._bus(ctx, bus))),
            ]

    async def _guard(self, coro):
        try:
            await coro
        except Exception as exc:  # noqa: BLE001 - any failure of an action is reported at the end
            self.error = self.error or exc

    async def _pins(self, ctx, actions):
        tb, t0 = ctx.tb, ctx.timebase.t0_cycles
        for a in actions:
            c = t0 + a["cycle"]
            if a["op"] == "inject":
                await tb.wait_cycle(c - INJECT_LEAD_CYCLES)
                tb.inject(
                    a["axis"], c, a["length_cycles"], a["mask"], a.get("count", 1), a.get("period_cycles", 0)
                )
            elif a["op"] == "estop":
                await tb.wait_cycle(c)
                tb.set_estop(a["pressed"])
            else:
                await tb.wait_cycle(c)
                self.probes.append([a["cycle"], tb.drive_enable()])

    async def _bus(self, ctx, actions):
        bus, t0 = ctx.bus, ctx.timebase.t0_cycles
        for a in actions:
            c = t0 + a["cycle"]
            word = await bus.access(a["address"], a.get("value"), cycle=c)
            if bus.free_cycle - BUS_ACCESS_CYCLES != c:
                raise FaultError(f"{a['op']} action of cycle {a['cycle']} found the bus busy")
            if a["op"] == "read":
                self.reads.append([a["cycle"], a["address"], word])

    async def finish_async(self, ctx):
        for task in self.task or ():
            await task
        if self.error is not None:
            raise self.error
        return {"scenario_reads": self.reads, "scenario_probes": self.probes}


def make_hooks(fault: dict) -> LoopHooks:
    """The :class:`~deltaservo.sim.bittrue.LoopHooks` of a fault description (see the module
    docstring)."""
    kind = fault.get("kind")
    if kind == "stop":
        k = fault.get("after_strobes")
        _int("after_strobes", k)
        return StopAfterStrobes(k)
    if kind == "estop":
        c = fault.get("cycle")
        _int("cycle", c)
        return _Estop(c)
    if kind == "scenario":
        return _Scenario(fault.get("actions"))
    raise FaultError(f"unknown fault kind {kind!r}; choose from {', '.join(FAULT_KINDS)}")


# --- model backend side ----------------------------------------------------------------------------
def _model_port_base():
    from deltaservo.sim.model_loop import HdlModelPort

    return HdlModelPort


class ScenarioModelPort:
    """The model backend's FPGA (:class:`~deltaservo.sim.model_loop.HdlModelPort`) with the
    actions of a ``"scenario"`` fault applied at the same cycles as the co-simulation: e-stop pin
    levels, extra bus accesses (``reads``: ``[cycle, address, value]`` from t0), injector
    pulses XORed onto the scheduled encoder pins and probes (:meth:`probes`, after the run).
    Build it through :meth:`factory`.

    The model loop calls ``outputs_until(t_n)`` (pins final for cycles < t_n), then ``pins``
    for window n, then the accesses of window n (pins final up to the access): scheduled pin
    events are held back and merged with the pulses up to each call's cycle."""

    def __init__(self, regmap, start_pins, sample_rate_hz, actions):
        self.port = _model_port_base()(regmap, start_pins, sample_rate_hz)
        self.model = self.port.model
        self.actions = check_actions(actions)
        self.reads = []
        self.t0 = None
        self._n = regmap.n_axes
        self._real = [[] for _ in range(self._n)]  # pending scheduled (cycle, a, b)
        self._level = [tuple(p) for p in start_pins]  # scheduled level before the pending ones
        self._xor = [0] * self._n
        self._pulses = [[] for _ in range(self._n)]  # pending (cycle, xor)
        self._out = [tuple(p) for p in start_pins]  # last level given to the model
        self._bus_ops = []

    @classmethod
    def factory(cls, sample_rate_hz, actions, sink: list | None = None):
        """An ``fpga_factory`` for ``run_model_with``; ``sink`` receives the port it builds."""

        def make(regmap, start_pins):
            port = cls(regmap, start_pins, sample_rate_hz, actions)
            if sink is not None:
                sink.append(port)
            return port

        return make

    # the model loop's FpgaPort calls ---------------------------------------------------------
    def first_irq_high_cycle(self, after):
        c = self.port.first_irq_high_cycle(after)
        self.t0 = c - 1
        for a in self.actions:
            cyc = self.t0 + a["cycle"]
            if a["op"] == "estop":
                self.model.set_estop(cyc, 0 if a["pressed"] else 1)
            elif a["op"] == "inject":
                for pc, x in pulse_edges(a):
                    self._pulses[a["axis"]].append((self.t0 + pc, x))
            elif a["op"] != "probe":
                self._bus_ops.append((cyc, a))
        for p in self._pulses:
            p.sort()
        return c

    def outputs_until(self, cycle):
        self._settle(cycle)
        return self.port.outputs_until(cycle)

    def pins(self, axis, events):
        self._real[axis].extend(events)

    def read(self, address, cycle):
        self._settle(cycle + 1)
        return self.port.read(address, cycle)

    def write(self, address, value, cycle):
        self._settle(cycle + 1)
        self.port.write(address, value, cycle)

    def faults(self):
        self._settle(None)
        return self.port.faults()

    def probes(self) -> list[list[int]]:
        """``[cycle, drive_enable]`` of every probe action (from the model's change log)."""
        out = []
        for a in self.actions:
            if a["op"] == "probe":
                cyc = self.t0 + a["cycle"]
                if cyc >= self.model.now:
                    raise FaultError(f"probe cycle {a['cycle']} is after the end of the run")
                out.append([a["cycle"], [v for c, v in self.model.drive_enable_changes if c <= cyc][-1]])
        return out

    def _settle(self, upto):
        """Run the bus actions issued before ``upto`` and give the model every pin level of
        cycles < ``upto`` (``None``: everything)."""
        while self._bus_ops and (upto is None or self._bus_ops[0][0] < upto):
            cyc, a = self._bus_ops.pop(0)
            self._flush(cyc + 1)
            if a["op"] == "read":
                self.reads.append([a["cycle"], a["address"], self.port.read(a["address"], cyc)])
            else:
                self.port.write(a["address"], a["value"], cyc)
        self._flush(upto)

    def _flush(self, lim):
        for axis in range(self._n):
            real, pulses = self._real[axis], self._pulses[axis]
            if not real and not pulses:
                continue
            events = []
            level, xor, out = self._level[axis], self._xor[axis], self._out[axis]
            while True:
                rc = real[0][0] if real else None
                pc = pulses[0][0] if pulses else None
                c = min(x for x in (rc, pc) if x is not None) if (real or pulses) else None
                if c is None or (lim is not None and c >= lim):
                    break
                while real and real[0][0] == c:
                    level = real.pop(0)[1:]
                while pulses and pulses[0][0] == c:
                    xor = pulses.pop(0)[1]
                pin = (level[0] ^ (xor & 1), level[1] ^ (xor >> 1))
                if pin != out:
                    events.append((c, pin[0], pin[1], 0))
                    out = pin
            self._level[axis], self._xor[axis], self._out[axis] = level, xor, out
            if events:
                self.model.add_encoder_events(axis, events)
