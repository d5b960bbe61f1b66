"""quadgen.model: parameter files and the symbolic (SymPy) quadrotor model.

Conventions are those of docs/conventions.md; equation numbers are those of Idrissi & Annaz.
The names below are imported on first use (PEP 562), so that ``quadgen.model.errors`` and the
command line's help do not pay for pint and SymPy.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ParameterError": "quadgen.model.errors",
    "QuadgenError": "quadgen.model.errors",
    "QuadgenWarning": "quadgen.model.errors",
    "Parameters": "quadgen.model.parameters",
    "load_parameters": "quadgen.model.parameters",
    "QuadrotorModel": "quadgen.model.quadrotor",
    "build_model": "quadgen.model.quadrotor",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
