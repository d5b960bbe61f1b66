"""Shared fixtures: the session's builds, compiled C, models and functions.

- The matplotlib backend is fixed to Agg for every test.
- Compiled C goes to one content-addressed cache per test run (``QUADGEN_CACHE``), shared by
  every pytest-xdist worker of the run: a library is keyed by the sha256 of its source, header,
  compiler and flags (``quadgen.codegen.c_runtime.build_shared_library``), so a C source that
  two workers (or two tests) compile is compiled once, and the user's ``~/.cache/quadgen`` is
  never touched.
- A build's verification of its C against CasADi (``verify_c``) runs once per verified input
  in a run, in whichever worker builds it first: :func:`_verify_once` records each one that
  passed by the sha256 of the compiled library, P_simd.c and its flags, the CasADi functions,
  the parameters, the trim and the points (:func:`_verification_key`), and a later build of
  the same input takes that result.  The first is a full check, P_simd.c's paths included.
- The session's host libraries are optimised at -O1 (``QUADGEN_HOST_OPT``, unless the run sets
  it): it compiles the plant and its SIMD kernel in half the time of -O3, and the plant's
  results are the same bits at each level.  The shipped -O3 is built and verified on the covering set, and
  its results compared with -O1's bit for bit
  (``test_compiled.py::test_the_shipped_optimisation_builds_verifies_and_equals_the_suites``).
- Builds, models and functions are cached per worker by their configuration (the options
  replaced on the default preset).  :func:`pytest_collection_modifyitems` puts the tests of one
  configuration in one ``xdist_group``, so under ``--dist loadgroup`` they run in one worker and
  share them; every other test is in the group of its module (its module fixtures are made once).

Helpers (configurations, closed forms, tolerances) are in ``helpers.py``.
"""

import os
import shutil
import tempfile
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

from quadgen.model import build_model, load_parameters

_OWN_CACHE: list[str] = []


def pytest_configure(config):
    """The run's compile cache and host optimisation.  The process that runs the session (pytest's,
    or pytest-xdist's controller, before it starts its workers) makes the cache and sets
    QUADGEN_HOST_OPT where the run has not; the workers inherit both through their environment.  A worker, or a pytest that a test runs inside one, uses the cache it
    inherited and never removes it."""
    if "PYTEST_XDIST_WORKER" in os.environ and "QUADGEN_CACHE" in os.environ:
        return
    from helpers import SUITE_HOST_OPT

    os.environ.setdefault("QUADGEN_HOST_OPT", SUITE_HOST_OPT)
    os.environ["QUADGEN_CACHE"] = tempfile.mkdtemp(prefix="quadgen-test-cache-")
    _OWN_CACHE.append(os.environ["QUADGEN_CACHE"])


def pytest_unconfigure(config):
    """The process that made the run's compile cache removes it."""
    while _OWN_CACHE:
        shutil.rmtree(_OWN_CACHE.pop(), ignore_errors=True)


def pytest_addoption(parser):
    parser.addoption(
        "--exhaustive",
        action="store_true",
        help="the whole suite and the exhaustive lane (the tests marked exhaustive: the sweeps' "
        "configurations outside the suite's pairwise covering sets, and checks of half a minute or more); "
        "-m exhaustive runs the lane alone",
    )


def _named(item, config) -> bool:
    """Whether the command line names ``item`` by its node id (``path::test`` or ``path::test[id]``)."""
    for arg in config.args:
        path, sep, name = arg.partition("::")
        if sep and Path(path).resolve() == item.path:
            own = item.nodeid.partition("::")[2]
            if own == name or own.startswith((f"{name}[", f"{name}::")):
                return True
    return False


def pytest_collection_modifyitems(config, items):
    """The exhaustive lane and the xdist groups.

    - The tests marked exhaustive (the exhaustive lane: the configurations of a sweep outside the
      suite's pairwise covering sets, helpers.sweep, and checks of half a minute or more) are
      deselected unless the run asks for them: with ``--exhaustive``, with a ``-m`` expression
      that names the marker (``-m exhaustive`` runs the lane alone), or by node id.
    - The groups of ``--dist loadgroup``: a test with a ``config`` parameter (a configuration dict)
      joins the group of its configuration, so that all tests of one configuration, across
      modules, run in the worker that holds its builds; every other test joins the group of its
      module, so that a module's fixtures are made once (as ``loadscope`` would)."""
    from helpers import EXHAUSTIVE_ITEMS, base_config, config_id

    exhaustive = [item for item in items if item.get_closest_marker("exhaustive")]
    config.stash[EXHAUSTIVE_ITEMS] = [(item.nodeid, {m.name for m in item.iter_markers()}) for item in exhaustive]
    if not config.getoption("exhaustive") and "exhaustive" not in (config.getoption("markexpr") or ""):
        left_out = [item for item in exhaustive if not _named(item, config)]
        if left_out:
            config.hook.pytest_deselected(items=left_out)
            dropped = {id(item) for item in left_out}
            items[:] = [item for item in items if id(item) not in dropped]
    for item in items:
        c = getattr(item, "callspec", None) and item.callspec.params.get("config")
        if isinstance(c, dict) and "rotation" in c:
            item.add_marker(pytest.mark.xdist_group(config_id(base_config(c))))
        elif item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))


def _key(params) -> tuple:
    """The cache key of a set of parameters (:func:`_params` of some options): its content and its
    name, so that options that name a default (``real="double"``) or differ only in their order
    share one model, one set of functions and one build."""
    return params.fingerprint, params.source


_CMODEL_AS_DEFINED: dict = {}  # CModel's attributes at the start of the session (_verify_once)


def _verification_key(cmodel, functions, trim, n: int, dt: float) -> str | None:
    """The sha256 of everything :func:`quadgen.codegen.build.verify_c` reads, or None where it
    cannot be known (a CModel of a subclass, a wrapper, as the tests of the check itself use,
    or with a method replaced on it or on the class):
    the compiled library (its name is the sha256 of P.c, P_batch.c, their headers, the compiler
    and its flags), P_simd.c's texts and flags and the host optimisation, the CasADi functions compared with (serialized),
    the parameters' content, the trim and the check's n and dt."""
    import hashlib

    import numpy as np

    from quadgen.codegen.c_runtime import CModel, c_compiler, compiler_identity

    if type(cmodel) is not CModel or dict(vars(CModel)) != _CMODEL_AS_DEFINED:
        return None  # a wrapper, a subclass or a class that a test has patched: verified afresh
    if any(name in vars(cmodel) for name in _CMODEL_AS_DEFINED if not name.startswith("_")):
        return None  # a method replaced on the instance
    digest = hashlib.sha256()

    def add(part):
        data = part if isinstance(part, bytes) else str(part).encode()
        digest.update(f"{len(data)}:".encode() + data)

    add(cmodel.library_path.read_bytes())
    add(compiler_identity(c_compiler()))
    add(cmodel.optimization)  # P_simd.c's library is compiled at it (the plant's is in its name)
    if cmodel._simd_build is not None:
        names, texts, extra_flags, own_flags = cmodel._simd_build
        add(repr((names, extra_flags, sorted(own_flags.items()))))
        for name in sorted(texts):
            add(name)
            add(texts[name])
    add(repr((cmodel.prefix, np.dtype(cmodel.dtype).name, cmodel.nx, cmodel.nu, cmodel.ne, cmodel.n_params)))
    for name in ("dynamics", "dynamics_p", "jacobian", "jacobian_p", "jacobian_params", "step", "step_p"):
        add(getattr(functions, name).serialize())
    add(functions.model.params.fingerprint)
    add(np.asarray(trim.x, float).tobytes() + np.asarray(trim.u, float).tobytes())
    add(repr([r.speed for r in trim.rotors]))
    add(repr((int(n), float(dt))))
    return digest.hexdigest()


@pytest.fixture(scope="session", autouse=True)
def _verify_once():
    """The tests' one mechanism to share a check: ``quadgen build``'s verify_c runs once per
    verified input in a test run (:func:`_verification_key`; the runs of one key, in any worker,
    compare the same C with the same CasADi at the same points), and a build of an input
    verified before takes that result, as a build of a compiled C takes its library from the
    cache.  Only a verification that passed is recorded (in QUADGEN_CACHE/verified, the run's
    own); the first build of every input is verified in full, P_simd.c's paths included."""
    from quadgen.codegen import build as build_module
    from quadgen.codegen.c_runtime import CModel

    _CMODEL_AS_DEFINED.update(vars(CModel))
    original = build_module.verify_c

    def verify_once(cmodel, functions, trim, n=build_module.VERIFY_POINTS, dt=build_module.VERIFY_DT):
        key = _verification_key(cmodel, functions, trim, n, dt)
        if key is None:
            return original(cmodel, functions, trim, n, dt)
        mark = Path(os.environ["QUADGEN_CACHE"]) / "verified" / key
        if mark.is_file():
            return int(mark.read_text())
        points = original(cmodel, functions, trim, n, dt)
        try:
            mark.parent.mkdir(parents=True, exist_ok=True)
            partial = mark.with_name(f"{key}.{os.getpid()}")
            partial.write_text(str(points))
            os.replace(partial, mark)
        except OSError:  # a test's own QUADGEN_CACHE that cannot be written: nothing recorded
            pass
        return points

    build_module.verify_c = verify_once
    yield
    build_module.verify_c = original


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
        params = _params(paper_params, options)
        key = _key(params)
        if key not in cache:
            cache[key] = build_model(params)
        return cache[key]

    return make


@pytest.fixture(scope="session")
def functions_factory(model_factory, paper_params):
    """options -> the CasADi functions of ``model_factory(**options)`` (cached)."""
    from quadgen.codegen.functions import build_functions

    cache = {}

    def make(**options):
        key = _key(_params(paper_params, options))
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
        params = _params(paper_params, options)
        key = _key(params)
        if key not in cache:
            out = tmp_path_factory.mktemp("build") / "generated"
            result = build(params, out)
            cache[key] = (result, CModel.from_folder(out))
        return cache[key]

    return make


@pytest.fixture(scope="session")
def compiled(functions_factory, paper_params):
    """options -> (functions, CModel): the C of ``functions_factory(**options)`` with its trim
    (as ``quadgen build`` writes it, without the folder), compiled into the run's cache."""
    from quadgen.codegen.compiled import compile_functions
    from quadgen.codegen.linearize import linearize
    from quadgen.codegen.trim import limit_violation, solve_trim

    cache = {}

    def make(**options):
        key = _key(_params(paper_params, options))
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
