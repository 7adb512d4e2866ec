"""Code generation for the bit-true controllers' hot path: several one-joint steps fused into one.

The controllers (:mod:`~deltaservo.dsp.qmdds`, :mod:`~deltaservo.dsp.qpid`) generate each joint's
step as Python source built from integers only; fusing the three joints into one function saves the
call overhead that dominates a step in CPython (docs/dsp.md has the measured speeds).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

__all__ = ["fuse_steps", "AxesStep"]

#: ``f(states, meass, refs) -> (states, commands)``, one entry per joint in each tuple
AxesStep = Callable[
    [tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]], tuple[tuple[Any, ...], tuple[int, ...]]
]


def fuse_steps(sources: list[str], env: dict[str, object]) -> AxesStep:
    """Inline several generated one-joint step sources (``def name(state, meas, ref, ...)``,
    a body, one final ``return new_state, cmd``) into ``f(states, meass, refs)``.

    Every local name of joint j gets the suffix ``_j``; used by the controllers' ``axes_step``.
    """
    import re

    out = ["def axes_step(states, meass, refs, _new=tuple.__new__):"]
    rets = []
    for j, src in enumerate(sources):
        lines = src.strip("\n").split("\n")
        head, body = lines[0], lines[1:]
        defaults = re.findall(r"(\w+)=(\w+(?:\.\w+)?)", head)
        ret = body[-1].strip()
        assert ret.startswith("return ")
        names = set(re.findall(r"\b([a-z_][a-z0-9_]*)\s*(?:\+|-)?=(?!=)", "\n".join(body)))
        names |= {"state", "meas", "ref"} | {
            n
            for line in body
            for n in re.findall(r"^\s*([\w, ]+?)\s*=\s", line)
            for n in n.replace(" ", "").split(",")
        }
        names -= {d for d, _ in defaults}
        local = re.compile(r"\b(" + "|".join(sorted(names, key=len, reverse=True)) + r")\b")

        def sub(text: str, j: int = j, local: re.Pattern[str] = local) -> str:
            return local.sub(lambda m: f"{m.group(1)}_{j}", text)

        out.append(f"    state_{j} = states[{j}]")
        out.append(f"    meas_{j} = meass[{j}]")
        out.append(f"    ref_{j} = refs[{j}]")
        out += [sub(line) for line in body[:-1]]
        rets.append(sub(ret[len("return ") :]))
    news = ", ".join(r.rsplit(", ", 1)[0] for r in rets)
    cmds = ", ".join(r.rsplit(", ", 1)[1] for r in rets)
    out.append(f"    return ({news},), ({cmds},)")
    src = "\n".join(out) + "\n"
    g = dict(env)  # e.g. {"_S": the state class}, referenced by the one-joint sources
    g["tuple"] = tuple
    g["__builtins__"] = {}
    exec(compile(src, "<axes step>", "exec"), g)  # noqa: S102 (source built from ints only)
    fn = cast(AxesStep, g["axes_step"])
    fn.source = src  # type: ignore[attr-defined]
    return fn
