"""Shared fixtures: the session's builds, compiled C, models and functions.

- The matplotlib backend is fixed to Agg for every test.
- Compiled C goes to one content-addressed cache per test run (``QUADGEN_CACHE``), shared by
  every pytest-xdist worker of the run: a library is keyed by the sha256 of its source, header,
  compiler and flags (``quadgen.codegen.c_runtime.build_shared_library``), so a C source that
  two workers (or two tests) compile is compiled once, and the user's ``~/.cache/quadgen`` is
  never touched.
- Builds, models and functions are cached per worker by their configuration (the options
  replaced on the default preset).  :func:`pytest_collection_modifyitems` puts the tests of one
  configuration in one ``xdist_group``, so under ``--dist loadgroup`` they run in one worker and
  share them; every other test is in the group of its module (its module fixtures are made once).

Helpers (configurations, closed forms, tolerances) are in ``helpers.py``.
"""

import os
import shutil
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

from quadgen.model import build_model, load_parameters

_OWN_CACHE: list[str] = []


def pytest_configure(config):
    """The run's compile cache.  The process that runs the session (pytest's, or pytest-xdist's
    controller, before it starts its workers) makes it; the workers inherit QUADGEN_CACHE through
    their environment.  A worker, or a pytest that a test runs inside one, uses the cache it
    inherited and never removes it."""
    if "PYTEST_XDIST_WORKER" in os.environ and "QUADGEN_CACHE" in os.environ:
        return
    os.environ["QUADGEN_CACHE"] = tempfile.mkdtemp(prefix="quadgen-test-cache-")
    _OWN_CACHE.append(os.environ["QUADGEN_CACHE"])


def pytest_unconfigure(config):
    """The process that made the run's compile cache removes it."""
    while _OWN_CACHE:
        shutil.rmtree(_OWN_CACHE.pop(), ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    """The xdist groups of ``--dist loadgroup``: a test with a ``config`` parameter (a
    configuration dict) joins the group of its configuration, so that all tests of one
    configuration, across modules, run in the worker that holds its builds; every other test
    joins the group of its module, so that a module's fixtures are made once (as ``loadscope``
    would)."""
    from helpers import base_config, config_id

    for item in items:
        c = getattr(item, "callspec", None) and item.callspec.params.get("config")
        if isinstance(c, dict) and "rotation" in c:
            item.add_marker(pytest.mark.xdist_group(config_id(base_config(c))))
        elif item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


def _key(options: dict) -> tuple:
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in options.items()))


@pytest.fixture(scope="session")
def paper_params():
    return load_parameters()


def _params(paper_params, options: dict):
    """The default preset with ``options`` replaced, or, where ``options`` name a ``preset``, that one."""
    options = dict(options)
    base = load_parameters(options.pop("preset")) if "preset" in options else paper_params
    return base.replace(**options)


@pytest.fixture(scope="session")
def model_factory(paper_params):
    """options -> the model of the default preset with ``options`` replaced (cached)."""
    cache = {}

    def make(**options):
        key = _key(options)
        if key not in cache:
            cache[key] = build_model(_params(paper_params, options))
        return cache[key]

    return make


@pytest.fixture(scope="session")
def functions_factory(model_factory):
    """options -> the CasADi functions of ``model_factory(**options)`` (cached)."""
    from quadgen.codegen.functions import build_functions

    cache = {}

    def make(**options):
        key = _key(options)
        if key not in cache:
            cache[key] = build_functions(model_factory(**options))
        return cache[key]

    return make


@pytest.fixture(scope="session")
def built(tmp_path_factory, paper_params):
    """options -> (BuildResult, CModel): ``quadgen build`` of the default preset with ``options``
    replaced, into a folder of the session, and the folder's C loaded (cached)."""
    from quadgen.codegen.build import build
    from quadgen.codegen.c_runtime import CModel

    cache = {}

    def make(**options):
        key = _key(options)
        if key not in cache:
            out = tmp_path_factory.mktemp("build") / "generated"
            result = build(_params(paper_params, options), out)
            cache[key] = (result, CModel.from_folder(out))
        return cache[key]

    return make


@pytest.fixture(scope="session")
def compiled(functions_factory):
    """options -> (functions, CModel): the C of ``functions_factory(**options)`` with its trim
    (as ``quadgen build`` writes it, without the folder), compiled into the run's cache."""
    from quadgen.codegen.compiled import compile_functions
    from quadgen.codegen.linearize import linearize
    from quadgen.codegen.trim import limit_violation, solve_trim

    cache = {}

    def make(**options):
        key = _key(options)
        if key not in cache:
            fns = functions_factory(**options)
            trim = solve_trim(fns)
            no_hover = limit_violation(fns.model.params, trim)
            c = (
                compile_functions(fns, None, None, no_hover)
                if no_hover
                else compile_functions(fns, trim, linearize(fns, trim))
            )
            cache[key] = (fns, c)
        return cache[key]

    return make
