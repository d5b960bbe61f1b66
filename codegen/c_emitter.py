"""Emit the body of a C function from a CasADi SX function's instruction list.

CasADi's algorithm is a straight-line list of instructions on a small work vector; each
becomes one C statement on a local array ``w``.  The output is C99 with no heap, no globals
and no calls but libm's.  In float mode literals carry an ``f`` suffix and libm's float
functions (``sinf``, ...) are used, so a single-precision FPU never falls back to double.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import casadi as ca

from quadgen.model.errors import QuadgenError

_LIBM = {
    ca.OP_SQRT: "sqrt", ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan",
    ca.OP_ASIN: "asin", ca.OP_ACOS: "acos", ca.OP_ATAN: "atan", ca.OP_EXP: "exp", ca.OP_LOG: "log",
    ca.OP_FABS: "fabs", ca.OP_SINH: "sinh", ca.OP_COSH: "cosh", ca.OP_TANH: "tanh",
    ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil",
}
_LIBM2 = {ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_ATAN2: "atan2", ca.OP_FMIN: "fmin",
          ca.OP_FMAX: "fmax", ca.OP_COPYSIGN: "copysign", ca.OP_HYPOT: "hypot"}
_INFIX = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


@dataclass(frozen=True)
class CArgument:
    """A C array argument of an emitted function.

    ``index`` maps CasADi's nonzero index (dense, column-major) to the C array index.
    """

    name: str
    index: Callable[[int], int] = staticmethod(lambda k: k)  # type: ignore[assignment]


def row_major(rows: int, cols: int) -> Callable[[int], int]:
    """Column-major nonzero k of a dense rows x cols matrix to its row-major C index."""
    return lambda k: (k % rows) * cols + k // rows


def c_literal(value: float, real: str) -> str:
    """A C floating literal that round-trips ``value`` (17 significant digits for double)."""
    if not math.isfinite(value):
        raise QuadgenError(f"the generated code would hold a non-finite constant ({value})")
    if real == "float":
        text = f"{float(value):.9g}"
    else:
        text = repr(float(value))
    if not any(c in text for c in ".en"):
        text += ".0"
    return text + ("f" if real == "float" else "")


def emit_body(fn: ca.Function, inputs: Sequence[CArgument], outputs: Sequence[CArgument], real: str,
              real_type: str, indent: str = "  ") -> str:
    """C statements computing ``fn``'s outputs from its inputs (all dense vectors/matrices)."""
    suffix = "f" if real == "float" else ""
    for k in range(fn.n_out()):
        if not fn.sparsity_out(k).is_dense():
            raise QuadgenError(f"{fn.name()}: output {k} must be dense for C emission")
    lines = [f"{indent}{real_type} w[{max(fn.sz_w(), 1)}];"]
    read = {fn.instruction_input(k)[0] for k in range(fn.n_instructions()) if fn.instruction_id(k) == ca.OP_INPUT}
    lines += [f"{indent}(void){arg.name}; /* not read by this function */" for j, arg in enumerate(inputs) if j not in read]
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        i = fn.instruction_input(k)
        o = fn.instruction_output(k)
        if op == ca.OP_INPUT:
            arg = inputs[i[0]]
            lines.append(f"{indent}w[{o[0]}] = {arg.name}[{arg.index(i[1])}];")
        elif op == ca.OP_OUTPUT:
            res = outputs[o[0]]
            lines.append(f"{indent}{res.name}[{res.index(o[1])}] = w[{i[0]}];")
        elif op == ca.OP_CONST:
            lines.append(f"{indent}w[{o[0]}] = {c_literal(fn.instruction_constant(k), real)};")
        elif op == ca.OP_ASSIGN:
            lines.append(f"{indent}w[{o[0]}] = w[{i[0]}];")
        elif op in _INFIX:
            lines.append(f"{indent}w[{o[0]}] = w[{i[0]}] {_INFIX[op]} w[{i[1]}];")
        elif op == ca.OP_NEG:
            lines.append(f"{indent}w[{o[0]}] = -w[{i[0]}];")
        elif op == ca.OP_SQ:
            lines.append(f"{indent}w[{o[0]}] = w[{i[0]}] * w[{i[0]}];")
        elif op == ca.OP_TWICE:
            lines.append(f"{indent}w[{o[0]}] = w[{i[0]}] + w[{i[0]}];")
        elif op == ca.OP_INV:
            lines.append(f"{indent}w[{o[0]}] = {c_literal(1.0, real)} / w[{i[0]}];")
        elif op in _LIBM:
            lines.append(f"{indent}w[{o[0]}] = {_LIBM[op]}{suffix}(w[{i[0]}]);")
        elif op in _LIBM2:
            lines.append(f"{indent}w[{o[0]}] = {_LIBM2[op]}{suffix}(w[{i[0]}], w[{i[1]}]);")
        elif op == ca.OP_SIGN:
            one = c_literal(1.0, real)
            lines.append(f"{indent}w[{o[0]}] = w[{i[0]}] > 0 ? {one} : (w[{i[0]}] < 0 ? -{one} : {c_literal(0.0, real)});")
        else:
            raise QuadgenError(f"{fn.name()}: CasADi operation {_OP_NAMES.get(op, op)} has no C emission")
    return "\n".join(lines)
