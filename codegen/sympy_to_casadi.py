"""Translate SymPy expressions into CasADi SX by walking the expression graph.

Each SymPy node is translated once (memoised on the node), so subexpressions that SymPy
shares stay shared in the SX graph.  No strings, no ``lambdify``, no ``eval``.

A product's factors that depend on the model parameters only (and numbers) are multiplied
first, into one parameter-only value: SymPy flattens ``q r (Iy - Iz) / Ix`` into one product of
four factors, and this keeps ``(Iy - Iz) / Ix`` together, so the C computes it once from the
parameters (the compiler folds it) and the run-time product is ``q r c`` (two multiplications,
no division).

A product of three or more run-time factors multiplies first the pair of its factors that the
most products of the translated expressions hold (when at least two do), and keeps that pair's
value for the other such products: the rotation matrix's c(phi) s(theta) c(psi) and
c(phi) s(theta) s(psi) (eqs. 9-10) share c(phi) s(theta), as an expert writes them.  The count
takes in every product (also k a b with a parameter-only k, which is still formed as (k a) b and
so does not reuse a b): a pair may be formed first that only one product then uses, which moves
the rounding, not the number of multiplications.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Mapping
from itertools import combinations

import casadi as ca
import sympy as sp

from quadgen.model.errors import QuadgenError


class UnsupportedExpression(QuadgenError):
    """A SymPy node that has no CasADi counterpart here."""


_UNARY = {
    sp.sin: ca.sin,
    sp.cos: ca.cos,
    sp.tan: ca.tan,
    sp.asin: ca.asin,
    sp.acos: ca.acos,
    sp.atan: ca.atan,
    sp.sinh: ca.sinh,
    sp.cosh: ca.cosh,
    sp.tanh: ca.tanh,
    sp.exp: ca.exp,
    sp.log: ca.log,
    sp.Abs: ca.fabs,
    sp.sign: ca.sign,
}


class SympyToCasadi:
    """A translator bound to a mapping from SymPy symbols to CasADi SX scalars.

    Parameters
    ----------
    symbols : Mapping[sp.Symbol, ca.SX | float]
        What each free symbol becomes: an SX input element, or a constant.
    parameters : Collection[sp.Symbol]
        The model parameters among them: a product's parameter-only factors are multiplied first
        (see the module docstring).
    """

    def __init__(self, symbols: Mapping[sp.Symbol, object], parameters: Collection[sp.Symbol] = ()):
        self._memo: dict = dict(symbols)
        self._parameter_only: dict = {s: True for s in parameters}
        self._parameters = frozenset(parameters)
        self._pair_counts: Counter = Counter()
        self._counted: set = set()  # the products already counted, over every call

    def __call__(self, expr) -> ca.SX:
        """Translate a SymPy scalar expression or matrix (to an SX column or matrix)."""
        self._count_shared_pairs(expr)
        if isinstance(expr, sp.MatrixBase):
            rows, cols = expr.shape
            out = ca.SX(rows, cols)
            for i in range(rows):
                for j in range(cols):
                    out[i, j] = self._convert(expr[i, j])
            return out
        return self._convert(sp.sympify(expr))

    def _convert(self, node):
        # Iterative post-order walk: expressions may be deeper than Python's recursion limit.
        stack = [(node, False)]
        memo = self._memo
        while stack:
            current, expanded = stack.pop()
            if current in memo:
                continue
            if current.is_Atom or expanded:
                memo[current] = self._translate(current)
                self._parameter_only[current] = self._is_parameter_only(current)
                continue
            stack.append((current, True))
            stack.extend((arg, False) for arg in current.args if arg not in memo)
        return memo[node]

    def _is_parameter_only(self, node) -> bool:
        """True for a number, a parameter, or a node whose arguments all are (arguments first;
        a symbol of the table that is not a parameter, a state or an input, is not)."""
        if node in self._parameter_only:
            return self._parameter_only[node]
        if node.is_Atom:
            return bool(node.is_number)
        return all(self._parameter_only.get(a, False) for a in node.args)

    def _translate(self, node):
        memo = self._memo
        if node.is_Symbol:
            raise UnsupportedExpression(f"free symbol '{node}' has no CasADi value (not a state, input or parameter)")
        if node.is_Integer:
            return ca.SX(int(node))
        if node.is_Rational or node.is_Float:
            return ca.SX(float(node))
        if node is sp.pi:
            return ca.SX(float(sp.pi))
        if node is sp.E:
            return ca.SX(float(sp.E))
        if node.is_Add:
            args = [memo[a] for a in node.args]
            total = args[0]
            for a in args[1:]:
                total = total + a
            return total
        if node.is_Mul:
            # the parameter-only factors first, in SymPy's order, then the others in SymPy's order,
            # with the most shared pairs of the others multiplied first (see the module docstring)
            constant = [memo[a] for a in node.args if self._parameter_only.get(a, False)]
            runtime = [memo[a] for a in self._paired(self._runtime_factors(node))]
            args = constant + runtime
            prod = args[0]
            for a in args[1:]:
                prod = prod * a
            return prod
        if node.is_Pow:
            base, exponent = memo[node.args[0]], node.args[1]
            if exponent.is_Integer:
                n = int(exponent)
                if n == 2:
                    return base * base
                if n == -1:
                    return 1 / base
                return ca.constpow(base, n) if n > 0 else 1 / ca.constpow(base, -n)
            if exponent == sp.Rational(1, 2):
                return ca.sqrt(base)
            if exponent == sp.Rational(-1, 2):
                return 1 / ca.sqrt(base)
            return ca.power(base, memo[exponent])
        for sympy_fn, casadi_fn in _UNARY.items():
            if node.func is sympy_fn:
                return casadi_fn(memo[node.args[0]])
        if node.func is sp.atan2:
            return ca.atan2(memo[node.args[0]], memo[node.args[1]])
        if node.func in (sp.Max, sp.Min):
            fold = ca.fmax if node.func is sp.Max else ca.fmin
            args = [memo[a] for a in node.args]
            out = args[0]
            for a in args[1:]:
                out = fold(out, a)
            return out
        raise UnsupportedExpression(
            f"SymPy node {type(node).__name__} ({sp.sstr(node)[:60]}) has no CasADi translation"
        )

    def _runtime_factors(self, node) -> list:
        """The factors of the product ``node`` that are not parameter-only, in SymPy's order."""
        return [a for a in node.args if not self._parameter_only.get(a, False)]

    def _count_shared_pairs(self, expr) -> None:
        """Count, over the distinct products in ``expr`` (each once over all calls), each pair of
        their run-time factors."""
        roots = list(expr) if isinstance(expr, sp.MatrixBase) else [sp.sympify(expr)]
        seen = self._counted
        stack = roots
        while stack:
            node = stack.pop()
            if node in seen or node.is_Atom:
                continue
            seen.add(node)
            if node.is_Mul:
                factors = [a for a in node.args if not a.free_symbols <= self._parameters]
                self._pair_counts.update(frozenset(pair) for pair in combinations(factors, 2))
            stack.extend(node.args)

    def _paired(self, factors: list) -> list:
        """``factors`` with, while three or more remain, the pair that the most products share
        (at least two; the first in order on a tie) replaced by its product (translated once)."""
        while len(factors) >= 3:
            best, count = None, 1
            for a, b in combinations(factors, 2):
                n = self._pair_counts[frozenset((a, b))]
                if n > count:
                    best, count = (a, b), n
            if best is None:
                break
            pair = sp.Mul(*best)
            if pair not in self._memo:
                self._memo[pair] = self._memo[best[0]] * self._memo[best[1]]
                self._parameter_only[pair] = False
            factors = [pair] + [f for f in factors if f not in best]
        return factors


def to_casadi(expr, symbols: Mapping[sp.Symbol, object], parameters: Collection[sp.Symbol] = ()) -> ca.SX:
    """Translate ``expr`` with the symbol mapping ``symbols`` (see :class:`SympyToCasadi`)."""
    return SympyToCasadi(symbols, parameters)(expr)
