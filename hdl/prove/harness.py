"""Building blocks of the proof harnesses: the real core elaborated in place, its internal signals
found by name (for the invariants k-induction needs), registered past values, and mutants.

A harness elaborates the real core (``core.elaborate``) and adds that very Module as its
submodule, so the proof is about the design as built, not a copy. The Module is kept so that a
harness can read internal state (``inner``) and a mutant can append statements to it: in
Amaranth the last assignment to a signal in a module wins, so a statement added after the core's
own logic overrides it, which is how a deliberately broken core is made without editing it.
"""

from __future__ import annotations

from typing import Any, ClassVar

from amaranth import Elaboratable, Module, ResetSignal, Signal
from amaranth.hdl import Assume

__all__ = ["ProofHarness", "inner", "past", "UnknownBug"]


class UnknownBug(ValueError):
    """A harness was asked for a mutation it does not know."""


def inner(module: Module, name: str) -> Signal:
    """The signal called ``name`` that ``module`` (an elaborated core) drives."""
    found = [s for s in module._driving if s.name == name]  # no public walk in 0.5
    if len(found) != 1:
        raise KeyError(f"{len(found)} signals named {name!r} driven by the core")
    return found[0]


def past(m: Module, value: Any, cycles: int = 1, init: int = 0) -> Any:
    """``value`` as it was ``cycles`` clocks ago (``init`` before that)."""
    for k in range(cycles):
        q = Signal(len(value), init=init, name=f"past{k}")
        m.d.sync += q.eq(value)
        value = q
    return value


class ProofHarness(Elaboratable):
    """Base of the harnesses: reset held low (the formal initial state is the reset state; every
    register starts at its init value), and an optional named ``bug`` to inject.

    Subclasses set ``BUGS`` (name -> what the mutation breaks) and implement ``build(m, bug)``.
    """

    BUGS: ClassVar[dict[str, str]] = {}

    def __init__(self, bug: str | None = None):
        # a harness built but not elaborated is a proof not run (unknown bug, missing tools), not a
        # design left unconnected: no UnusedElaboratable warning at its collection
        self._MustUse__used = True
        if bug is not None and bug not in self.BUGS:
            raise UnknownBug(f"unknown bug {bug!r} for {type(self).__name__}")
        self.bug = bug

    def elaborate(self, platform):
        m = Module()
        m.d.comb += Assume(~ResetSignal("sync"))
        self.build(m, self.bug)
        return m

    def build(self, m: Module, bug: str | None) -> None:
        raise NotImplementedError

    @staticmethod
    def core(m: Module, name: str, component: Any) -> Module:
        """Elaborate the real ``component`` as submodule ``name``; return its Module."""
        component._MustUse__silence = True  # elaborated here, not through Fragment.get
        cm = component.elaborate(None)
        m.submodules[name] = cm
        return cm
