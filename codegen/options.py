"""The ``[codegen]`` table of a parameter file: how the C is emitted, and its C rules.

:mod:`quadgen.model.parameters` reads the table as written (its keys and defaults,
``CODEGEN_DEFAULTS``) and knows nothing of C.  This module owns what the values mean for the
C: the prefix is a C identifier and not a keyword, the RK4 sub-steps are unrolled into one
function (so they are bounded), and the real type is one of C's floating types.
:func:`codegen_options` checks the table and is how every part of :mod:`quadgen.codegen`
reads it; the CLI calls it when it loads a file, so a bad ``[codegen]`` value is refused by
every command, as any other bad value is, in one line naming the file, the key and the value.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

from quadgen.model.errors import ParameterError
from quadgen.model.parameters import Parameters, load_parameters

# C11's keywords (ISO/IEC 9899:2011, 6.4.1): a prefix that is one would not compile.
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic "
    "_Generic _Noreturn _Static_assert _Thread_local".split()
)

# The most RK4 sub-steps one P_step call may unroll: 64 sub-steps of the paper's model are 21,645
# CasADi instructions in one C function (100 were 33,777), and more buy nothing a smaller dt does not.
MAX_SUBSTEPS = 64

# The C floating types the generated code may compute in (every constant round-trips through it).
REAL_TYPES = ("double", "float")

# What each key may be, as the parameter reference (docs/reference/parameters.md) shows it.
RULES = MappingProxyType(
    {
        "prefix": "a C identifier that is not a C keyword",
        "substeps": f"an integer from 1 to {MAX_SUBSTEPS}",
        "real": " | ".join(f'"{t}"' for t in REAL_TYPES),
    }
)


@dataclass(frozen=True)
class CodegenOptions:
    """The checked ``[codegen]`` table.

    Attributes
    ----------
    prefix : str
        The C identifier that starts every emitted name (``quadrotor_step``, ``QUADROTOR_NX``).
    substeps : int
        RK4 sub-steps per ``P_step`` call, 1 to :data:`MAX_SUBSTEPS`, each unrolled.
    real : str
        The C type the code computes in, ``"double"`` or ``"float"``.
    """

    prefix: str
    substeps: int
    real: str


def codegen_options(params: Parameters) -> CodegenOptions:
    """The set's ``[codegen]`` table (:attr:`Parameters.codegen`), checked against the C rules.

    Raises
    ------
    ParameterError
        Naming the set, ``codegen.KEY`` and the value, for a prefix that is not a C identifier
        or is a C keyword, sub-steps that are not an integer from 1 to :data:`MAX_SUBSTEPS`, or
        a real type other than those of :data:`REAL_TYPES`.
    """
    table, source = params.codegen, params.source
    prefix, substeps, real = table["prefix"], table["substeps"], table["real"]
    if not isinstance(prefix, str) or not prefix.isidentifier() or not prefix.isascii():
        raise ParameterError(
            source, "codegen.prefix", prefix, "must be a C identifier (letters, digits, '_', not starting with a digit)"
        )
    if prefix in C_KEYWORDS or prefix.lower() in C_KEYWORDS:
        raise ParameterError(source, "codegen.prefix", prefix, "is a C keyword; choose another prefix")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= MAX_SUBSTEPS:
        raise ParameterError(
            source,
            "codegen.substeps",
            substeps,
            f"must be an integer from 1 to {MAX_SUBSTEPS} (each sub-step is unrolled in the C and CasADi "
            "step: for a finer step, call P_step more often with a smaller dt)",
        )
    if real not in REAL_TYPES or not isinstance(real, str):
        raise ParameterError(source, "codegen.real", real, "must be one of " + RULES["real"])
    return CodegenOptions(prefix=prefix, substeps=substeps, real=real)


def load_checked(path) -> Parameters:
    """:func:`~quadgen.model.parameters.load_parameters`, then :func:`codegen_options`: the set
    with its ``[codegen]`` table checked too, as every command of the CLI reads ``--params``."""
    params = load_parameters(path)
    codegen_options(params)
    return params
