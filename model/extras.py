"""The optional dependencies: which extra of ``pyproject.toml`` provides which module, and the
one-line refusal when it is missing.

The core install (the model, the CasADi functions, trim, linearisation, the C, ``quadgen
params``, ``show``, ``check-paper``, ``trim``, ``linearize``, ``build``, ``bench``) needs
casadi, sympy, numpy, scipy, pint and jinja2 only.  Everything else is imported through
:func:`require`, at the point of use, so that a missing extra is named in one line
(:class:`MissingExtraError`: exit status 2 on the command line, no traceback).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from quadgen.model.errors import QuadgenError

# module -> (extra, the package as the message names it)
EXTRA_OF = {
    "matplotlib": ("studies", "matplotlib"),
    "tqdm": ("studies", "tqdm"),  # progress bars on a terminal; without it, none
    "fmpy": ("fmu", "fmpy"),
    "dask.distributed": ("dask", "dask[distributed]"),
    "control": ("control", "python-control"),
    "pyulog": ("ulog", "pyulog"),
    "gymnasium": ("gym", "gymnasium"),
}


class MissingExtraError(QuadgenError):
    """An optional module is not installed (or does not import); the message names its extra."""

    def __init__(self, purpose: str, module: str, detail: str = ""):
        extra, distribution = EXTRA_OF[module]
        self.module = module
        self.extra = extra
        super().__init__(
            f"{purpose}: needs {distribution}, from the {extra} extra: pip install 'quadgen[{extra}]'"
            + (f" ({detail})" if detail else "")
        )


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module`` (a key of :data:`EXTRA_OF`), or raise :class:`MissingExtraError`.

    ``purpose`` is what needs it, as the user asked for it: ``"simulate"``, ``"export fmu"``,
    ``"to_control"``; it starts the message.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        name = getattr(exc, "name", None) or ""
        if isinstance(exc, ModuleNotFoundError) and (module == name or module.startswith(name + ".")):
            raise MissingExtraError(purpose, module) from None
        # installed but broken: a dependency of its own is missing, or a binary for another Python
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise MissingExtraError(purpose, module, f"import failed: {first}") from None


def available(module: str) -> bool:
    """Whether :func:`require` of ``module`` would succeed (imports it if so)."""
    try:
        require(module, "")
    except MissingExtraError:
        return False
    return True


def installed_version() -> str:
    """quadgen's version as installed (``pyproject.toml``'s), or ``unknown (not installed)`` for a
    source tree run without installing: ``quadgen --version`` and the FMU's generationTool."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("quadgen")
    except PackageNotFoundError:
        return "unknown (not installed)"


def usable_cores() -> int:
    """The cores this process may run on (its affinity on Linux, else the machine's): the default
    thread count of the C batch calls and the default worker count of the Monte Carlo."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)
