"""Straight-line C from a CasADi SX function: named single-assignment temporaries.

CasADi's algorithm is a list of instructions on a small work vector.  This module turns it into
a list of statements in which every value is named once (``const P_real t12 = t3 * t7;``) and the
compiler allocates the registers:

- inputs are read where they are used, through the caller's access strings
  (``x[QUADROTOR_STATE_PHI]``), so the layout macros appear at every access;
- the model parameters are one input vector of the SX function.  Each is read through a
  *parameter access* string: the name of a ``static const`` today, ``p->m`` for a function that
  takes a parameter struct.  Values that depend on parameters and literals only are computed
  once, at the top of the body, as ``c1, c2, ...`` with their formula in parameter names as a
  comment; the compiler folds them when the parameters are constants;
- equal operations on equal operands are computed once (value numbering);
- outputs are stored after every value is computed, only at their structural nonzeros, so an
  output array may be the same memory as an input array.

The result is data (:class:`Body`); the C text around it comes from the templates of
``codegen/templates``.  In float mode literals carry an ``f`` suffix and libm's float functions
(``sinf``, ...) are used, so a single-precision FPU never falls back to double.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca

from quadgen.model.aero import NORM_FLOOR
from quadgen.model.errors import QuadgenError

_LIBM = {
    ca.OP_SQRT: "sqrt",
    ca.OP_SIN: "sin",
    ca.OP_COS: "cos",
    ca.OP_TAN: "tan",
    ca.OP_ASIN: "asin",
    ca.OP_ACOS: "acos",
    ca.OP_ATAN: "atan",
    ca.OP_EXP: "exp",
    ca.OP_LOG: "log",
    ca.OP_FABS: "fabs",
    ca.OP_SINH: "sinh",
    ca.OP_COSH: "cosh",
    ca.OP_TANH: "tanh",
    ca.OP_FLOOR: "floor",
    ca.OP_CEIL: "ceil",
}
_LIBM2 = {
    ca.OP_POW: "pow",
    ca.OP_CONSTPOW: "pow",
    ca.OP_ATAN2: "atan2",
    ca.OP_FMIN: "fmin",
    ca.OP_FMAX: "fmax",
    ca.OP_COPYSIGN: "copysign",
    ca.OP_HYPOT: "hypot",
}
_INFIX = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_COMPARISONS = {ca.OP_LT: "<", ca.OP_LE: "<="}
_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


# Numbers of the derivation that are neither parameters nor structural, each with what it is.
NAMED_LITERALS = {float(NORM_FLOOR): "NORM_FLOOR, the airspeed floor of model/aero.py [m^2/s^2]"}


def structural_literal(c: float) -> str | None:
    """What a literal of the derivation is, if it is structural: 0, a small dyadic fraction (the 2
    of a derivative, the 1/4 of the inverted mixer) or one times sqrt(2) (the 'x' frame's 45-degree
    arms), as text ("2", "-1/4", "sqrt(2)/4"), or one of NAMED_LITERALS; None for any other
    number, which must be a named parameter instead.  The test is relative: a literal matches a
    fraction to 1e-9 of its own size (1e-20 is not "0", and sqrt(3) is no fraction)."""
    if c == 0:
        return "0"
    if c in NAMED_LITERALS:
        return NAMED_LITERALS[c]
    for factor, name in ((1.0, ""), (math.sqrt(2.0), "sqrt(2)")):
        q16 = c / factor * 16
        if abs(q16) > 256 or round(q16) == 0 or abs(q16 - round(q16)) > 1e-9 * abs(q16):
            continue
        num, den = round(q16), 16
        while den > 1 and num % 2 == 0:
            num, den = num // 2, den // 2
        if not name:
            return f"{num}" if den == 1 else f"{num}/{den}"
        head = {1: name, -1: f"-{name}"}.get(num, f"{num}*{name}")
        return head if den == 1 else f"{head}/{den}"
    return None


def _plain(known: str) -> bool:
    """A literal a reader takes in at a glance, written in place: an integer or a half."""
    return known.lstrip("-").isdigit() or known.lstrip("-") == "1/2"


@dataclass(frozen=True)
class CArray:
    """An array argument: ``element(k)`` is the C index text of CasADi's nonzero k."""

    name: str
    element: Callable[[int], str]
    what: str = ""  # the comment that opens this output's block
    label: Callable[[int], str] | None = None  # a comment on the store of nonzero k
    lane: str = ""  # a second index after the element's (``x[QUADROTOR_STATE_PHI][j]``: column j of an SoA block)

    def access(self, k: int) -> str:
        return f"{self.name}[{self.element(k)}]" + (f"[{self.lane}]" if self.lane else "")


@dataclass(frozen=True)
class CParameters:
    """The model-parameter input: ``access[k]`` reads parameter k, ``names[k]`` is its symbol."""

    access: tuple[str, ...]
    names: tuple[str, ...]
    name: str = ""  # the C argument they are read from (``p``), if any: reported when unread


@dataclass(frozen=True)
class Statement:
    """``const P_real name = expr;`` (a value), or ``name = expr;`` (a store into an output)."""

    name: str
    expr: str
    comment: str = ""


@dataclass(frozen=True)
class OutputBlock:
    what: str
    name: str
    stores: tuple[Statement, ...]


# How an operation is counted in a body's comment (SymForce prints such a count per function):
# CasADi's operation -> the category of the C it becomes (x * x is a multiplication, x + x an
# addition, 1 / x a division).
_COUNTED = {
    ca.OP_ADD: "addition",
    ca.OP_TWICE: "addition",
    ca.OP_SUB: "subtraction",
    ca.OP_MUL: "multiplication",
    ca.OP_SQ: "multiplication",
    ca.OP_DIV: "division",
    ca.OP_INV: "division",
    ca.OP_NEG: "negation",
    ca.OP_SIGN: "sign",
    **{op: "comparison" for op in _COMPARISONS},
    **{op: f"{name} call" for op, name in {**_LIBM, **_LIBM2}.items()},
}
_PLURAL = {"addition": "additions", "subtraction": "subtractions", "multiplication": "multiplications"}


def count_text(counts: dict[str, int]) -> str:
    """``{"addition": 2, "sin call": 1}`` -> "2 additions, 1 sin call" (a fixed order: the
    arithmetic first, then the calls by name)."""
    order = ["addition", "subtraction", "multiplication", "division", "negation", "comparison", "sign"]
    keys = [k for k in order if k in counts] + sorted(k for k in counts if k not in order)
    return ", ".join(f"{counts[k]} {k if counts[k] == 1 else _PLURAL.get(k, k + 's')}" for k in keys)


@dataclass(frozen=True)
class Body:
    """A function body: unread inputs, parameter-derived values, temporaries, output stores.

    ``operations`` counts the operations of the temporaries (run time) and ``parameter_operations``
    those of the constants (parameter-only: folded by the compiler where the parameters are
    constants, computed on each call in a ``_p`` function), by category (``"multiplication"``,
    ``"sin call"``, ...): the emitted graph after value numbering, one per C operator or call.
    """

    unused: tuple[str, ...]
    constants: tuple[Statement, ...]
    temporaries: tuple[Statement, ...]
    outputs: tuple[OutputBlock, ...]
    operations: tuple[tuple[str, int], ...] = ()
    parameter_operations: tuple[tuple[str, int], ...] = ()

    @property
    def operation_text(self) -> str:
        """The count for the function's comment: "12 additions, 3 sin calls" (or "none")."""
        return count_text(dict(self.operations)) or "none"

    @property
    def parameter_operation_text(self) -> str:
        return count_text(dict(self.parameter_operations))


# The smallest normal float [-]: a float literal below it in magnitude is written 0 (rounding noise
# of a trim, 1e-46 rad of roll, would otherwise be "truncated to zero" by the compiler, an error
# under -Werror, or become a subnormal that float arithmetic on many MCUs flushes anyway).
FLOAT_MIN_NORMAL = 1.1754943508222875e-38


def c_literal(value: float, real: str) -> str:
    """A C floating literal that round-trips ``value`` (17 significant digits for double; 9 for
    float, where a magnitude below FLOAT_MIN_NORMAL is written 0)."""
    if not math.isfinite(value):
        raise QuadgenError(f"the generated code would hold a non-finite constant ({value})")
    if real == "float":
        text = f"{float(value) if abs(value) >= FLOAT_MIN_NORMAL else 0.0:.9g}"
    else:
        text = repr(float(value))
    if not any(c in text for c in ".en"):
        text += ".0"
    return text + ("f" if real == "float" else "")


@dataclass
class _Value:
    ref: str  # how C refers to it
    kind: str  # "input" | "literal" | "parameter" | "constant" | "temporary"
    formula: str = ""  # in parameter names, for kinds "parameter", "literal" and "constant"
    precedence: int = 9  # of ``formula``: 9 atom, 2 product, 1 sum


def _formula(op: int, args: Sequence[_Value]) -> tuple[str, int]:
    def wrap(v: _Value, need: int) -> str:
        return v.formula if v.precedence >= need else f"({v.formula})"

    if op in (ca.OP_ADD, ca.OP_SUB):
        return f"{wrap(args[0], 1)} {_INFIX[op]} {wrap(args[1], 2)}", 1
    if op == ca.OP_MUL:
        return f"{wrap(args[0], 2)}*{wrap(args[1], 3)}", 2
    if op == ca.OP_DIV:
        return f"{wrap(args[0], 2)}/{wrap(args[1], 3)}", 2
    if op == ca.OP_INV:
        return f"1/{wrap(args[0], 3)}", 2
    if op == ca.OP_NEG:
        return f"-{wrap(args[0], 3)}", 2
    if op == ca.OP_SQ:
        return f"{wrap(args[0], 9)}^2", 3
    if op == ca.OP_TWICE:
        return f"2*{wrap(args[0], 3)}", 2
    if op in _LIBM:
        return f"{_LIBM[op]}({args[0].formula})", 9
    if op in _LIBM2:
        return f"{_LIBM2[op]}({args[0].formula}, {args[1].formula})", 9
    return f"{_OP_NAMES.get(op, op)}(...)", 9


def emit_body(
    fn: ca.Function, inputs: Sequence[CArray | CParameters], outputs: Sequence[CArray], real: str, name_prefix: str = ""
) -> Body:
    """The statements computing ``fn``'s outputs from its inputs (see the module docstring).

    ``name_prefix`` keeps the names of two bodies in one C scope apart (``c``/``t`` by default).
    """
    suffix = "f" if real == "float" else ""
    lit = lambda v: c_literal(v, real)  # noqa: E731
    work: dict[int, int] = {}  # work-vector slot -> value number
    values: list[_Value] = []
    numbering: dict[tuple, int] = {}
    constants: list[Statement] = []
    temporaries: list[Statement] = []
    stores: dict[int, list[Statement]] = {k: [] for k in range(fn.n_out())}
    read: set[int] = set()
    counts: dict[str, int] = {}  # operations of the temporaries, by category (_COUNTED)
    parameter_counts: dict[str, int] = {}  # ... and of the constants

    def number(key: tuple, make: Callable[[], _Value]) -> int:
        if key not in numbering:
            numbering[key] = len(values)
            values.append(make())
        return numbering[key]

    def derived(op: int, args: list[int], expr: str) -> _Value:
        operands = [values[a] for a in args]
        if all(v.kind in ("literal", "parameter", "constant") for v in operands):
            formula, precedence = _formula(op, operands)
            name = f"{name_prefix}c{len(constants) + 1}"
            constants.append(Statement(name, expr, formula))
            parameter_counts[_COUNTED[op]] = parameter_counts.get(_COUNTED[op], 0) + 1
            return _Value(name, "constant", formula, precedence)
        name = f"{name_prefix}t{len(temporaries) + 1}"
        temporaries.append(Statement(name, expr))
        counts[_COUNTED[op]] = counts.get(_COUNTED[op], 0) + 1
        return _Value(name, "temporary")

    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        i = fn.instruction_input(k)
        o = fn.instruction_output(k)
        if op == ca.OP_INPUT:
            arg = inputs[i[0]]
            read.add(i[0])
            if isinstance(arg, CParameters):
                make = lambda a=arg, n=i[1]: _Value(a.access[n], "parameter", a.names[n])  # noqa: E731
            else:
                make = lambda a=arg, n=i[1]: _Value(a.access(n), "input")  # noqa: E731
            work[o[0]] = number(("input", i[0], i[1]), make)
            continue
        if op == ca.OP_OUTPUT:
            res = outputs[o[0]]
            stores[o[0]].append(
                Statement(res.access(o[1]), values[work[i[0]]].ref, res.label(o[1]) if res.label else "")
            )
            continue
        if op == ca.OP_CONST:
            c = float(fn.instruction_constant(k))
            known = structural_literal(c)
            if known is None:
                raise QuadgenError(
                    f"{fn.name()}: the literal {c!r} is not structural (0, a small fraction, or one "
                    "times sqrt(2)); it should be a named parameter"
                )
            if _plain(known):
                make = lambda c=c, known=known: _Value(lit(c), "literal", known, 9 if c >= 0 else 2)  # noqa: E731
            else:  # named, with what it is: const P_real c3 = -0.35355339059327379; /* -sqrt(2)/4 */

                def make(c=c, known=known):
                    name = f"{name_prefix}c{len(constants) + 1}"
                    constants.append(Statement(name, lit(c), known))
                    return _Value(name, "constant", known, 2)

            work[o[0]] = number(("const", c.hex()), make)
            continue
        if op == ca.OP_ASSIGN:
            work[o[0]] = work[i[0]]
            continue
        arity = 2 if op in _INFIX or op in _LIBM2 or op in _COMPARISONS else 1
        args = [work[j] for j in i[:arity]]
        a = [values[j].ref for j in args]
        if op in _INFIX:
            expr = f"{a[0]} {_INFIX[op]} {a[1]}"
        elif op == ca.OP_NEG:
            expr = f"-{a[0]}"
        elif op == ca.OP_SQ:
            expr = f"{a[0]} * {a[0]}"
        elif op == ca.OP_TWICE:
            expr = f"{a[0]} + {a[0]}"
        elif op == ca.OP_INV:
            expr = f"{lit(1.0)} / {a[0]}"
        elif op in _LIBM:
            expr = f"{_LIBM[op]}{suffix}({a[0]})"
        elif op in _LIBM2:
            expr = f"{_LIBM2[op]}{suffix}({a[0]}, {a[1]})"
        elif op == ca.OP_SIGN:
            expr = f"({a[0]} > {lit(0.0)}) ? {lit(1.0)} : (({a[0]} < {lit(0.0)}) ? -{lit(1.0)} : {lit(0.0)})"
        elif op in _COMPARISONS:  # 1 or 0, as CasADi evaluates them (the derivative of fmax/fmin has them)
            expr = f"({a[0]} {_COMPARISONS[op]} {a[1]}) ? {lit(1.0)} : {lit(0.0)}"
        else:
            raise QuadgenError(f"{fn.name()}: CasADi operation {_OP_NAMES.get(op, op)} has no C emission")
        work[o[0]] = number(("op", op, *args), lambda op=op, args=args, expr=expr: derived(op, args, expr))

    unused = tuple(arg.name for j, arg in enumerate(inputs) if j not in read and arg.name)
    blocks = tuple(OutputBlock(res.what, res.name, tuple(stores[k])) for k, res in enumerate(outputs))
    return Body(
        unused,
        tuple(constants),
        tuple(temporaries),
        blocks,
        tuple(sorted(counts.items())),
        tuple(sorted(parameter_counts.items())),
    )
