"""Logic shapes that survive synthesis: nets yosys keeps, so ABC's area recovery cannot re-chain
the logic behind them into deeper paths (it otherwise deepens LUT-only paths up to the delay of
the design's 32-bit carry chains; see docs/hdl.md, timing rounds)."""

from amaranth import Cat, Const, Signal

__all__ = ["kept", "kept_eq"]


def kept(m, name, value):
    """``value`` through a wire yosys keeps (``keep`` attribute): ABC may not merge logic across
    it, so the tree shape written here (its depth) survives area recovery."""
    wire = Signal(len(value), name=name, attrs={"keep": 1})
    m.d.comb += wire.eq(value)
    return wire


def kept_eq(m, name, a, b):
    """``a == b`` (up to 32 bits) as a 2-level tree of kept nets: one LUT per 2 bits (4 for a
    constant ``b``), one per 4 of those; the caller's gate is the third level."""
    chunk = 4 if isinstance(b, int) else 2
    if isinstance(b, int):
        b = Const(b, len(a))
    parts = [kept(m, f"{name}_b{k}", a[k : k + chunk] == b[k : k + chunk]) for k in range(0, len(a), chunk)]
    groups = [kept(m, f"{name}_g{k}", Cat(*parts[k : k + 4]).all()) for k in range(0, len(parts), 4)]
    return groups[0] if len(groups) == 1 else Cat(*groups).all()
