"""C99 from the bit-true steps' own source: the generated Python a law or estimator runs is parsed
and rewritten as a C function, so the firmware's C and the model are one description.

The steps (:mod:`.qmdds`, :mod:`.qpid` generate theirs; :mod:`.measure`'s are plain functions)
compute on exact Python ints. C has 64-bit words, so every expression's range is derived first
(interval arithmetic from the declared formats of the inputs and the state; a comparison with a
constant narrows the range inside its branch, which is how a written-out saturation bounds a
value), and each node is emitted as

* ``int64_t`` arithmetic when its range and its operands' ranges fit 64 bits (no overflow can
  occur, so the C result is the exact one), or
* ``ds_i128`` (two 64-bit words, two's complement, helpers in :data:`RUNTIME`) when the exact
  value needs more, e.g. a 32-bit coefficient times a 64-bit accumulator; a value needing more than
  127 bits raises :class:`CGenError`.

Python semantics kept exactly: ``>>`` floors (a negative operand is shifted portably by
``ds_asr64``: ``~(~x >> n)``, no implementation-defined shift of a negative value), ``<<`` is a
multiplication (no undefined left shift of a negative value), ``&`` with a non-negative mask takes
the low bits of the two's complement word, ``//`` is ``ds_div64`` (unsigned division, no
library call) where the ranges prove the numerator >= 0 and the divisor >= 1 (else refused).
Every store into a state field, a measurement or the command is checked to fit the declared
format (else :class:`CGenError`), so the narrowing casts in the C never change a value.

Grammar accepted (what the generators emit): tuple unpacking of a struct argument, ``=`` and
``+=``/``-=`` of names, ``if``/``elif``/``else``, ``x if c else y``, comparisons (one operator),
``and``/``or``/``not``, ``+ - * >> << &``, ``//`` (a numerator proven >= 0 and a divisor proven
>= 1: then the floor is the unsigned quotient), unary ``-``, int literals, and one final ``return``.
Anything else raises :class:`CGenError` naming the construct.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from deltaservo.dsp import fixed as fx
from deltaservo.dsp.cruntime import RUNTIME

__all__ = [
    "CGenError",
    "Field",
    "Arg",
    "Out",
    "CFunction",
    "translate",
    "RUNTIME",
    "c_type",
    "int_literal",
    "floor_shift_src",
    "step_source",
]

I64_MIN, I64_MAX = -(1 << 63), (1 << 63) - 1
I128_MIN, I128_MAX = -(1 << 127), (1 << 127) - 1

_C_KEYWORDS = frozenset(
    [
        "auto",
        "break",
        "case",
        "char",
        "const",
        "continue",
        "default",
        "do",
        "double",
        "else",
        "enum",
        "extern",
        "float",
        "for",
        "goto",
        "if",
        "inline",
        "int",
        "long",
        "register",
        "restrict",
        "return",
        "short",
        "signed",
        "sizeof",
        "static",
        "struct",
        "switch",
        "typedef",
        "union",
        "unsigned",
        "void",
        "volatile",
        "while",
    ]
)


class CGenError(ValueError):
    """A step the C generator cannot express (one line naming the construct or the value)."""


@dataclass(frozen=True)
class Field:
    """A C field or scalar: ``c`` its lvalue text (``s->aw``), ``fmt`` its format (None: a flag)."""

    c: str
    fmt: fx.QFormat | None


@dataclass(frozen=True)
class Arg:
    """A Python argument: a struct unpacked into ``fields`` (in order), or a scalar (one field)."""

    name: str
    fields: tuple[Field, ...]


@dataclass(frozen=True)
class Out:
    """One element of the returned tuple: stored into ``fields`` (``return_fmt`` set instead: the
    C function's return value, ``int32_t``)."""

    fields: tuple[Field, ...] = ()
    return_fmt: fx.QFormat | None = None


@dataclass(frozen=True)
class CFunction:
    """Body lines of the C function (declarations first, 4-space indented) and whether it returns."""

    lines: tuple[str, ...]
    returns: bool


def c_type(fmt: fx.QFormat | None) -> str:
    """C type of a word in ``fmt`` (a flag: ``int32_t``)."""
    if fmt is None:
        return "int32_t"
    if fmt.word_bits > 64:
        raise CGenError(f"format {fmt.name} is wider than 64 bits")
    if fmt.word_bits > 32 or not fmt.signed:
        return "int64_t" if fmt.word_bits > 31 or fmt.signed else "int32_t"
    return "int32_t"


def int_literal(v: int) -> str:
    """An ``int64_t`` constant expression of ``v`` (the INT64_MIN literal trap avoided)."""
    if v == I64_MIN:
        return "(-INT64_MAX - 1)"
    return f"INT64_C({v})" if v >= 0 else f"(-INT64_C({-v}))"


def _range(fmt: fx.QFormat | None) -> tuple[int, int]:
    return (0, 1) if fmt is None else (fmt.min_raw, fmt.max_raw)


def _fits64(iv: tuple[int, int]) -> bool:
    return iv[0] >= I64_MIN and iv[1] <= I64_MAX


def _union(a: tuple[int, int] | None, b: tuple[int, int]) -> tuple[int, int]:
    return b if a is None else (min(a[0], b[0]), max(a[1], b[1]))


class _AugToBin(ast.NodeTransformer):
    def visit_AugAssign(self, node: ast.AugAssign) -> ast.Assign:
        if not isinstance(node.target, ast.Name):
            raise CGenError("augmented assignment to a non-name")
        load = ast.Name(node.target.id, ast.Load())
        return ast.Assign([node.target], ast.BinOp(load, node.op, node.value))


def _what(node: ast.AST) -> str:
    return f"{type(node).__name__} `{ast.unparse(node).splitlines()[0]}`"


class _Translator:
    def __init__(
        self, args: Sequence[Arg], outs: Sequence[Out], names: dict[int, str], factor_names: dict[int, str]
    ):
        self.args = {a.name: a for a in args}
        self.outs = list(outs)
        self.names = names  # int value -> C spelling, anywhere
        self.factor_names = factor_names  # int value -> C spelling, as a factor of a product
        self.iv: dict[int, tuple[int, int]] = {}  # id(expr node) -> its range
        self.var: dict[str, tuple[int, int]] = {}  # local -> union of every value it holds
        self.flag: set[str] = set()  # locals holding flags
        self.read: set[str] = set()  # locals read somewhere (others are dropped)
        self.returned = False

    # --- pass 1: ranges ----------------------------------------------------------------------------

    def scan_block(self, body: list[ast.stmt], env: dict[str, tuple[int, int]]) -> dict[str, tuple[int, int]]:
        for st in body:
            env = self.scan_stmt(st, env)
        return env

    def _assign(
        self, name: str, iv: tuple[int, int], env: dict[str, tuple[int, int]], flag: bool = False
    ) -> dict[str, tuple[int, int]]:
        env = dict(env)
        env[name] = iv
        self.var[name] = _union(self.var.get(name), iv)
        if flag:
            self.flag.add(name)
        return env

    def scan_stmt(self, st: ast.stmt, env: dict[str, tuple[int, int]]) -> dict[str, tuple[int, int]]:
        if self.returned:
            raise CGenError("statement after the return")
        if isinstance(st, ast.Assign) and len(st.targets) == 1:
            t = st.targets[0]
            if isinstance(t, ast.Tuple) and isinstance(st.value, ast.Name) and st.value.id in self.args:
                arg = self.args[st.value.id]
                if len(t.elts) != len(arg.fields) or not all(isinstance(e, ast.Name) for e in t.elts):
                    raise CGenError(
                        f"unpacking of {arg.name} into {len(t.elts)} names, not {len(arg.fields)}"
                    )
                for e, f in zip(t.elts, arg.fields):
                    env = self._assign(e.id, _range(f.fmt), env, f.fmt is None)  # type: ignore[attr-defined]
                return env
            if isinstance(t, ast.Name):
                return self._assign(
                    t.id,
                    self.scan_expr(st.value, env),
                    env,
                    isinstance(st.value, ast.Constant) and isinstance(st.value.value, bool),
                )
        if isinstance(st, ast.If):
            self.scan_expr(st.test, env)
            a = self.scan_block(st.body, self.refine(st.test, env, True))
            b = self.scan_block(st.orelse, self.refine(st.test, env, False))
            return {k: _union(a.get(k), b[k]) if k in b else a[k] for k in a.keys() | b.keys()}
        if isinstance(st, ast.Return) and st.value is not None:
            self.returned = True
            for elt, out in zip(self._ret_elts(st.value), self.outs):
                for e, f in zip(self._out_elts(elt, out), out.fields or (Field("return", out.return_fmt),)):
                    iv = self.scan_expr(e, env)
                    lo, hi = _range(f.fmt)
                    if not (lo <= iv[0] and iv[1] <= hi):
                        raise CGenError(
                            f"`{ast.unparse(e)}` may reach {iv[0]}..{iv[1]}, outside "
                            f"{f.c}'s {f.fmt.name if f.fmt else 'flag'} range"
                        )
            return env
        raise CGenError(f"unsupported statement {_what(st)}")

    def _ret_elts(self, value: ast.expr) -> list[ast.expr]:
        if not isinstance(value, ast.Tuple) or len(value.elts) != len(self.outs):
            raise CGenError(f"return of {len(self.outs)} values expected, not `{ast.unparse(value)}`")
        return list(value.elts)

    def _out_elts(self, elt: ast.expr, out: Out) -> list[ast.expr]:
        if out.return_fmt is not None or (len(out.fields) == 1 and not isinstance(elt, ast.Call)):
            return [elt]
        if isinstance(elt, ast.Call):  # _new(_S, (a, b)) or QMeasurement(a, b)
            inner = elt.args[-1] if len(elt.args) == 2 and isinstance(elt.args[-1], ast.Tuple) else None
            elts = inner.elts if inner is not None else elt.args
        elif isinstance(elt, ast.Tuple):
            elts = elt.elts
        else:
            raise CGenError(f"returned struct must be a call or a tuple, not `{ast.unparse(elt)}`")
        if len(elts) != len(out.fields):
            raise CGenError(f"`{ast.unparse(elt)}` has {len(elts)} values, not {len(out.fields)}")
        return list(elts)

    def refine(
        self, test: ast.expr, env: dict[str, tuple[int, int]], truth: bool
    ) -> dict[str, tuple[int, int]]:
        """``env`` where ``test`` is ``truth`` (name-vs-constant comparisons narrow the name)."""
        if isinstance(test, ast.UnaryOp) and isinstance(test.op, ast.Not):
            return self.refine(test.operand, env, not truth)
        if isinstance(test, ast.BoolOp):
            if isinstance(test.op, ast.And) == truth:  # all hold: and-true, or-false
                for v in test.values:
                    env = self.refine(v, env, truth)
            return env
        if isinstance(test, ast.Compare) and len(test.ops) == 1:
            left, op, right = test.left, test.ops[0], test.comparators[0]
            k = self._const(right)
            if not isinstance(left, ast.Name) or k is None:
                return env
            if left.id not in env:
                return env
            lo, hi = env[left.id]
            name = {ast.Gt: "gt", ast.GtE: "ge", ast.Lt: "lt", ast.LtE: "le"}.get(type(op))
            if name is None:
                return env
            if not truth:
                name = {"gt": "le", "ge": "lt", "lt": "ge", "le": "gt"}[name]
            lo, hi = {
                "gt": (max(lo, k + 1), hi),
                "ge": (max(lo, k), hi),
                "lt": (lo, min(hi, k - 1)),
                "le": (lo, min(hi, k)),
            }[name]
            if lo > hi:  # a branch that cannot run: keep the bound itself
                lo = hi = k
            env = dict(env)
            env[left.id] = (lo, hi)
        return env

    def _const(self, e: ast.expr) -> int | None:
        if isinstance(e, ast.Constant) and isinstance(e.value, int) and not isinstance(e.value, bool):
            return e.value
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
            k = self._const(e.operand)
            return None if k is None else -k
        return None

    def scan_expr(self, e: ast.expr, env: dict[str, tuple[int, int]]) -> tuple[int, int]:
        iv = self._scan(e, env)
        if not (iv[0] >= I128_MIN and iv[1] <= I128_MAX):
            raise CGenError(f"`{ast.unparse(e)}` may need more than 128 bits ({iv[0]}..{iv[1]})")
        self.iv[id(e)] = iv
        return iv

    def _scan(self, e: ast.expr, env: dict[str, tuple[int, int]]) -> tuple[int, int]:
        if isinstance(e, ast.Constant):
            if isinstance(e.value, bool):
                return (int(e.value), int(e.value))
            if isinstance(e.value, int):
                return (e.value, e.value)
        if isinstance(e, ast.Name):
            self.read.add(e.id)
            if e.id in env:
                return env[e.id]
            if e.id in self.args and len(self.args[e.id].fields) == 1:
                f = self.args[e.id].fields[0]
                return self._assign(e.id, _range(f.fmt), env)[e.id]
            raise CGenError(f"name {e.id!r} used before it is assigned")
        if isinstance(e, ast.UnaryOp):
            a = self.scan_expr(e.operand, env)
            if isinstance(e.op, ast.USub):
                return (-a[1], -a[0])
            if isinstance(e.op, ast.Not):
                return (0, 1)
        if isinstance(e, ast.BinOp):
            a = self.scan_expr(e.left, env)
            b = self.scan_expr(e.right, env)
            op = type(e.op)
            if op is ast.Add:
                return (a[0] + b[0], a[1] + b[1])
            if op is ast.Sub:
                return (a[0] - b[1], a[1] - b[0])
            if op is ast.Mult:
                p = [x * y for x in a for y in b]
                return (min(p), max(p))
            if op is ast.FloorDiv:
                if a[0] < 0 or b[0] < 1 or not (_fits64(a) and _fits64(b)):
                    raise CGenError(
                        f"`{ast.unparse(e)}`: // needs a numerator >= 0 and a divisor >= 1 in 64 bits "
                        f"(ranges {a[0]}..{a[1]} and {b[0]}..{b[1]})"
                    )
                return (a[0] // b[1], a[1] // b[0])
            k = self._const(e.right)
            if op in (ast.RShift, ast.LShift) and k is not None and 0 < k < 127:
                return (a[0] >> k, a[1] >> k) if op is ast.RShift else (a[0] << k, a[1] << k)
            if op is ast.BitAnd and k is not None and 0 <= k <= I64_MAX:
                return (a[0], a[1]) if a[0] >= 0 and a[1] <= k and (k + 1) & k == 0 else (0, k)
        if isinstance(e, ast.IfExp):
            self.scan_expr(e.test, env)
            a = self.scan_expr(e.body, self.refine(e.test, env, True))
            b = self.scan_expr(e.orelse, self.refine(e.test, env, False))
            return _union(a, b)
        if isinstance(e, ast.Compare) and len(e.ops) == 1:
            self.scan_expr(e.left, env)
            self.scan_expr(e.comparators[0], env)
            return (0, 1)
        if isinstance(e, ast.BoolOp):
            for v in e.values:
                self.scan_expr(v, env)
            return (0, 1)
        raise CGenError(f"unsupported expression {_what(e)}")

    # --- pass 2: C -----------------------------------------------------------------------------

    def cname(self, name: str) -> str:
        # a scalar argument's local gets a suffix: its C source (e.g. ``w[0]``) keeps the name free
        bad = name in _C_KEYWORDS or name.startswith("ds_") or name in self.args
        return f"{name}_" if bad else name

    def wide_var(self, name: str) -> bool:
        return not _fits64(self.var[name])

    def emit_block(self, body: list[ast.stmt], ind: str) -> list[str]:
        out: list[str] = []
        for st in body:
            out += self.emit_stmt(st, ind)
        return out

    def emit_stmt(self, st: ast.stmt, ind: str) -> list[str]:
        if isinstance(st, ast.Assign):
            t = st.targets[0]
            if isinstance(t, ast.Tuple):
                assert isinstance(st.value, ast.Name)  # pass 1 accepted only an argument's unpacking
                arg = self.args[st.value.id]
                names = [e.id for e in t.elts if isinstance(e, ast.Name)]
                return [
                    f"{ind}{self.cname(n)} = {self._store(n, f.c, False)};"
                    for n, f in zip(names, arg.fields)
                    if n in self.read
                ]
            assert isinstance(t, ast.Name)
            if t.id not in self.read:
                return []  # a value nothing reads (side-effect free): dropped
            code, wide = self.expr(st.value)
            return [f"{ind}{self.cname(t.id)} = {self._store(t.id, code, wide)};"]
        if isinstance(st, ast.If):
            out = [f"{ind}if ({self.cond(st.test)}) {{"] + self.emit_block(st.body, ind + "    ")
            orelse = st.orelse
            while len(orelse) == 1 and isinstance(orelse[0], ast.If):
                out.append(f"{ind}}} else if ({self.cond(orelse[0].test)}) {{")
                out += self.emit_block(orelse[0].body, ind + "    ")
                orelse = orelse[0].orelse
            if orelse:
                out += [f"{ind}}} else {{"] + self.emit_block(orelse, ind + "    ")
            return out + [f"{ind}}}"]
        assert isinstance(st, ast.Return) and st.value is not None
        out, ret = [], None
        for elt, o in zip(self._ret_elts(st.value), self.outs):
            for e, f in zip(self._out_elts(elt, o), o.fields or (Field("", o.return_fmt),)):
                code, _ = self.expr(e, narrow=True)
                cast = f"({c_type(f.fmt)})({code})" if c_type(f.fmt) != "int64_t" else code
                if o.return_fmt is not None:
                    ret = cast
                else:
                    out.append(f"{ind}{f.c} = {cast};")
        if ret is not None:
            out.append(f"{ind}return {ret};")
        return out

    def _store(self, name: str, code: str, wide: bool) -> str:
        if self.wide_var(name) and not wide:
            return f"ds_from64({code})"
        return code

    def cond(self, e: ast.expr) -> str:
        code, _ = self.expr(e)
        if isinstance(e, (ast.Compare, ast.BoolOp)) or (
            isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.Not)
        ):
            return code
        return f"{code} != 0"

    def expr(self, e: ast.expr, narrow: bool = False) -> tuple[str, bool]:
        """(C text, wide) of ``e``: an int64_t expression unless its range needs ds_i128."""
        code, wide = self._expr(e)
        if wide and _fits64(self.iv[id(e)]):
            return f"ds_to64({code})", False
        return code, wide

    def _w(self, e: ast.expr) -> str:
        if isinstance(e, ast.Name) and self.wide_var(e.id):
            return self.cname(e.id)  # already wide: no narrowing and widening again
        code, wide = self.expr(e)
        return code if wide else f"ds_from64({code})"

    def _expr(self, e: ast.expr) -> tuple[str, bool]:
        fits = _fits64(self.iv[id(e)])
        if isinstance(e, ast.Constant):
            v = int(e.value)  # type: ignore[arg-type]  # an int: pass 1 refused the rest
            if isinstance(e.value, bool):
                return str(v), False
            return (
                (self.names.get(v, int_literal(v)), False)
                if fits
                else (f"ds_make({(v >> 64) & (2**64 - 1):#x}u, {v & (2**64 - 1):#x}u)", True)
            )
        if isinstance(e, ast.Name):
            name = e.id
            return self.cname(name), self.wide_var(name)
        if isinstance(e, ast.UnaryOp):
            if isinstance(e.op, ast.Not):
                return f"!({self.cond(e.operand)})", False
            k = self._const(e)
            if k is not None and fits:
                return (f"(-{self.names[-k]})" if -k in self.names else int_literal(k)), False
            a, wa = self.expr(e.operand)
            return (f"(-{a})", False) if fits and not wa else (f"ds_neg({self._w(e.operand)})", True)
        if isinstance(e, ast.BinOp):
            return self._binop(e, fits)
        if isinstance(e, ast.IfExp):
            c = self.cond(e.test)
            if fits:
                return f"({c} ? {self.expr(e.body)[0]} : {self.expr(e.orelse)[0]})", False
            return f"({c} ? {self._w(e.body)} : {self._w(e.orelse)})", True
        if isinstance(e, ast.Compare):
            sym = {ast.Gt: ">", ast.GtE: ">=", ast.Lt: "<", ast.LtE: "<=", ast.Eq: "==", ast.NotEq: "!="}[
                type(e.ops[0])
            ]
            (a, wa), (b, wb) = self.expr(e.left), self.expr(e.comparators[0])
            if not wa and not wb:
                return f"({a} {sym} {b})", False
            return f"(ds_cmp({self._w(e.left)}, {self._w(e.comparators[0])}) {sym} 0)", False
        assert isinstance(e, ast.BoolOp)
        op = " && " if isinstance(e.op, ast.And) else " || "
        return "(" + op.join(self.cond(v) for v in e.values) + ")", False

    def _binop(self, e: ast.BinOp, fits: bool) -> tuple[str, bool]:
        op = type(e.op)
        if op in (ast.Add, ast.Sub, ast.Mult):
            (a, wa), (b, wb) = self.expr(e.left), self.expr(e.right)
            if op is ast.Mult:
                ka, kb = self._const(e.left), self._const(e.right)
                a = self.factor_names.get(ka, a) if ka is not None else a
                b = self.factor_names.get(kb, b) if kb is not None else b
            sym = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}[op]
            if fits and not wa and not wb:
                return f"({a} {sym} {b})", False
            if op is ast.Mult:
                if wa or wb:
                    wide_a = a if wa else f"ds_from64({a})"
                    wide_b = b if wb else f"ds_from64({b})"
                    return f"ds_mulw({wide_a}, {wide_b})", True
                return f"ds_mul({a}, {b})", True
            fn = "ds_add" if op is ast.Add else "ds_sub"
            return f"{fn}({self._w(e.left)}, {self._w(e.right)})", True
        if op is ast.FloorDiv:  # pass 1 proved both in 64 bits, numerator >= 0, divisor >= 1
            return f"ds_div64({self.expr(e.left)[0]}, {self.expr(e.right)[0]})", False
        k = self._const(e.right)
        assert k is not None
        a, wa = self.expr(e.left)
        lo = self.iv[id(e.left)][0]
        if op is ast.RShift:
            return floor_shift_src(a, k, wa, lo >= 0), wa
        if op is ast.LShift:
            if fits and not wa and k < 63:
                return f"({a} * {int_literal(1 << k)})", False
            return f"ds_shl({self._w(e.left)}, {k}u)", True
        word = f"{a}.lo" if wa else f"(uint64_t){a}"
        return f"(int64_t)({word} & UINT64_C({k:#x}))", False


def floor_shift_src(a: str, n: int, wide: bool, nonneg: bool) -> str:
    """C of ``a >> n`` as Python computes it (floor of a / 2**n): ``a`` a ds_i128 when ``wide``,
    else an int64_t (``nonneg``: known >= 0, where C's own shift is defined and the same)."""
    if wide:
        return f"ds_asr({a}, {n}u)"
    return f"({a} >> {n})" if nonneg else f"ds_asr64({a}, {n}u)"


def translate(
    src: str,
    args: Sequence[Arg],
    outs: Sequence[Out],
    names: dict[int, str] | None = None,
    factor_names: dict[int, str] | None = None,
) -> CFunction:
    """C body of the one function in ``src`` (see the module docstring).

    ``args``: the Python parameters the C reads (by name; others, e.g. ``_S=``, are ignored);
    ``outs``: where each element of the returned tuple goes; ``names``: int value -> C spelling
    used for that literal anywhere (e.g. a limit's macro); ``factor_names``: the same for a literal
    that is a factor of a product (a coefficient's macro).
    """
    tree = ast.parse(src)
    fns = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
    if len(fns) != 1:
        raise CGenError(f"expected one function in the step source, found {len(fns)}")
    fn = _AugToBin().visit(fns[0])
    t = _Translator(args, outs, dict(names or {}), dict(factor_names or {}))
    t.scan_block(fn.body, {})
    if not t.returned:
        raise CGenError(f"{fn.name}: no return statement")
    decls = []
    for name in (n for n in t.var if n in t.read):
        if name in t.args:
            f = t.args[name].fields[0]
            src_c = f"ds_from64({f.c})" if t.wide_var(name) else f.c
            decls.append(f"    {'ds_i128' if t.wide_var(name) else 'int64_t'} {t.cname(name)} = {src_c};")
        else:
            ty = "int32_t" if name in t.flag else ("ds_i128" if t.wide_var(name) else "int64_t")
            init = "ds_from64(0)" if ty == "ds_i128" else "0"
            decls.append(f"    {ty} {t.cname(name)} = {init};")
    body = t.emit_block(fn.body, "    ")
    return CFunction(tuple(decls + body), any(o.return_fmt is not None for o in outs))


def step_source(fn: Callable[..., object]) -> str:
    """The source of a step: ``fn.source`` for a generated one, else the function's own text."""
    import inspect
    import textwrap

    src = getattr(fn, "source", None)
    return src if isinstance(src, str) else textwrap.dedent(inspect.getsource(fn))
