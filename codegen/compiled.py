"""The generated C of a parameter set as a ctypes-backed :class:`~quadgen.codegen.c_runtime.CModel`,
without a build.

:func:`compile_model` runs the pipeline of ``quadgen build`` (:func:`quadgen.codegen.pipeline.generate`:
derive, trim, linearise, render the C) and compiles the C into the content-addressed cache of
:mod:`quadgen.codegen.c_runtime`.  It writes no output
folder, no ``model.json`` and does not verify the C against CasADi (the build does).  The same
C source and compiler give the same cached library, so a second call compiles nothing.

For a folder written by ``quadgen build`` use :meth:`CModel.from_folder` instead.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from quadgen.codegen.c_code import CSources, generate_c
from quadgen.codegen.c_runtime import CModel
from quadgen.codegen.functions import ModelFunctions
from quadgen.codegen.linearize import LinearModel, error_states
from quadgen.codegen.options import codegen_options
from quadgen.codegen.pipeline import generate
from quadgen.codegen.trim import TrimResult
from quadgen.model.parameters import Parameters


def compile_functions(
    functions: ModelFunctions, trim: TrimResult | None, lin: LinearModel | None, no_hover: str | None = None
) -> CModel:
    """The C of ``functions`` with the trim constants of ``trim`` and ``lin``, compiled (cached).

    ``trim`` and ``lin`` are None, and ``no_hover`` says why, for a vehicle that cannot hover
    (as for :func:`~quadgen.codegen.c_code.generate_c`).  For the studies that trim elsewhere than
    the build's hover; :func:`compile_model` is the build's C.
    """
    return _compile(functions, generate_c(functions, trim, lin, no_hover))


def compile_model(params: Parameters) -> CModel:
    """The C that ``quadgen build`` would write for ``params``, compiled into the cache.

    The same pipeline as the build (:func:`quadgen.codegen.pipeline.generate`): the hover trim at
    the origin, yaw 0, linearised without discretisation.  A vehicle that cannot hover gets its C
    without them, as in the build (which also warns; this function does not).

    Raises
    ------
    QuadgenError
        If the trim does not converge, no C compiler is found or the C does not compile.
    """
    generated = generate(params)
    return _compile(generated.functions, generated.sources)


def _compile(functions: ModelFunctions, sources: CSources) -> CModel:
    options = codegen_options(functions.model.params)
    with tempfile.TemporaryDirectory(prefix="quadgen-c-") as tmp:
        source = sources.write(Path(tmp))  # P.c and P_batch.c, compiled into one library
        return CModel(
            source,
            options.prefix,
            options.real,
            functions.model.nx,
            functions.model.nu,
            n_params=len(functions.model.parameters),
            n_error=len(error_states(functions.model)),
        )
