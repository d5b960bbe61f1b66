"""A compiled model without a build (compile_model) and from a build folder (CModel.from_folder)."""

import json
from pathlib import Path

import numpy as np
import pytest

from helpers import AIRFRAME_COVERING, AIRFRAME_FAST, COVERING_CONFIGURATIONS, c_config_id, first_fast
from quadgen.codegen import c_runtime
from quadgen.codegen.build import build, random_operating_points
from quadgen.codegen.c_runtime import CModel
from quadgen.codegen.compiled import compile_model
from quadgen.model.errors import QuadgenError


@pytest.fixture(scope="module")
def voltage_params(paper_params):
    return paper_params.replace(rotation="exact", inputs="voltage", frame="x", inductance=True)


@pytest.fixture(scope="module")
def voltage_build(built):
    """The session's build of the voltage configuration with the inductance (conftest.py), one of
    the fast lane's covering set (tests/helpers.py), so that the fast lane builds it once."""
    return built(rotation="exact", inputs="voltage", frame="x", inductance=True)[0]


def test_compile_model_gives_the_builds_c(voltage_build, voltage_params):
    built = voltage_build
    from_build = CModel.from_folder(built.out_dir)
    compiled = compile_model(voltage_params)
    assert (
        (compiled.nx, compiled.nu, compiled.dtype) == (from_build.nx, from_build.nu, np.float64) == (20, 4, np.float64)
    )
    # The same C source: the same library in the content-addressed cache.
    assert compiled.library_path == from_build.library_path
    xs, us = random_operating_points(built.functions, built.trim, 16, 99)
    for x, u in zip(xs, us):
        np.testing.assert_array_equal(compiled.dynamics(x, u), from_build.dynamics(x, u))
        np.testing.assert_array_equal(compiled.step(x, u, 1e-4), from_build.step(x, u, 1e-4))
        for a, b in zip(compiled.jacobian(x, u), from_build.jacobian(x, u)):
            np.testing.assert_array_equal(a, b)
        # And both are the model: the C against CasADi (as the build verifies, rtol 1e-12).
        want = np.array(built.functions.dynamics(x, u)).ravel()
        np.testing.assert_allclose(compiled.dynamics(x, u), want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


def test_second_compile_hits_the_cache_without_a_compiler(voltage_params, monkeypatch):
    first = compile_model(voltage_params)
    calls = []

    def no_compiler(cmd, *args, **kwargs):
        calls.append(cmd)
        raise AssertionError(f"a compiler was run: {cmd}")

    monkeypatch.setattr(c_runtime.subprocess, "run", no_compiler)
    second = compile_model(voltage_params)
    assert calls == [] and second.library_path == first.library_path
    x = np.full(second.nx, 0.1)
    np.testing.assert_array_equal(second.dynamics(x, np.full(4, 6.0)), first.dynamics(x, np.full(4, 6.0)))
    # A change of the parameters changes the source, so that one is compiled (and fails here).
    with pytest.raises(AssertionError, match="a compiler was run"):
        compile_model(voltage_params.replace(m=0.9))


def test_from_folder_reads_prefix_real_and_sizes(tmp_path, paper_params):
    params = paper_params.replace(prefix="quad_f", real="float", inputs="wrench")
    out = build(params, tmp_path / "out").out_dir
    cmodel = CModel.from_folder(out)
    data = json.loads((out / "model.json").read_text())
    assert (
        (cmodel.nx, cmodel.nu, cmodel.dtype)
        == (len(data["states"]), len(data["inputs"]), np.float32)
        == (12, 4, np.float32)
    )
    trim = data["trim"]
    xdot = cmodel.dynamics(trim["x"], trim["u"])  # hover: every rate is zero to float rounding
    assert np.max(np.abs(xdot)) < 1e-4


def test_from_folder_without_model_json_is_one_clear_error(tmp_path):
    (tmp_path / "quadrotor.c").write_text("int x;\n")
    with pytest.raises(QuadgenError, match=r"no model.json; not a folder written by `quadgen build`") as info:
        CModel.from_folder(tmp_path)
    assert str(tmp_path) in str(info.value) and "\n" not in str(info.value)


def test_from_folder_with_model_json_but_no_c(tmp_path):
    (tmp_path / "model.json").write_text(
        json.dumps(
            {
                "codegen": {"prefix": "quadrotor", "real": "double"},
                "states": [{}] * 12,
                "inputs": [{}] * 4,
                "model_parameters": [],
            }
        )
    )
    with pytest.raises(QuadgenError, match="quadrotor.c or quadrotor.h is missing"):
        CModel.from_folder(tmp_path)
    (tmp_path / "model.json").write_text("{}")
    with pytest.raises(QuadgenError, match="not a quadgen model description"):
        CModel.from_folder(tmp_path)


VERIFIED = (
    "dynamics",
    "step",
    "jacobian",
    "state_error",
    "simulate",
    "dynamics_p",
    "step_p",
    "jacobian_p",
    "jacobian_params",
    "simulate_p",
    "simulate_batch",
    "simulate_feedback",
    "simulate_batch_soa",
    "step_batch_soa",
)


class _OneWrong:
    """A CModel whose function ``name`` is off in one output entry by 1e-9 of the output's largest
    (a thousand times the double build's tolerance), every other function as compiled."""

    def __init__(self, cmodel, name):
        self._cmodel, self._name = cmodel, name

    def __getattr__(self, attr):
        value = getattr(self._cmodel, attr)
        if attr != self._name:
            return value

        def wrong(*args, **kwargs):
            out = value(*args, **kwargs)
            first = out[0] if isinstance(out, tuple) else out
            first.flat[-1] += 1e-9 * (np.max(np.abs(first)) + 1.0)
            return out

        return wrong


@pytest.mark.parametrize("name", VERIFIED)
def test_the_build_verifies_every_emitted_function(built, name):
    """verify_c (the build's check before the folder is replaced) compares each of these with its
    CasADi twin: the compiled C passes, and a C wrong in only one of them is refused by name."""
    from quadgen.codegen.build import verify_c, verify_dt

    result, cmodel = built()
    dt = verify_dt(result.linear, 1)
    assert verify_c(cmodel, result.functions, result.trim, n=4, dt=dt) == 4
    with pytest.raises(QuadgenError, match=rf"disagrees with CasADi in {name}\b"):
        verify_c(_OneWrong(cmodel, name), result.functions, result.trim, n=4, dt=dt)


def _compiled_sources(monkeypatch) -> list[str]:
    """The sources the compiler is run on (-c) from now on, by file name."""
    compiled, run = [], c_runtime.subprocess.run

    def counting(cmd, *args, **kwargs):
        if "-c" in cmd:
            compiled.append(Path(cmd[cmd.index("-c") + 1]).name)
        return run(cmd, *args, **kwargs)

    monkeypatch.setattr(c_runtime.subprocess, "run", counting)
    return compiled


def test_an_object_is_compiled_once_for_every_library_that_holds_it(tmp_path, monkeypatch):
    """build_shared_library caches each object by its source, the headers it includes (also
    through another header) and its flags: P.c, in the library of P_batch.c and in that of
    P_simd.c, is compiled once; a change of a header it includes compiles it again, and a
    source with a computed include is always compiled."""
    monkeypatch.setenv("QUADGEN_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "src"
    src.mkdir()
    (src / "p.h").write_text("#define P_K 2.0\ndouble p_f(double x);\n")
    (src / "p.c").write_text('#include "p.h"\ndouble p_f(double x) { return P_K * x; }\n')
    for other in ("p_batch", "p_simd"):
        (src / f"{other}.h").write_text(f'#include "p.h"\ndouble {other}(double x);\n')
        (src / f"{other}.c").write_text(f'#include "{other}.h"\ndouble {other}(double x) {{ return p_f(x); }}\n')
    compiled = _compiled_sources(monkeypatch)
    batch = c_runtime.build_shared_library([src / "p.c", src / "p_batch.c"])
    simd = c_runtime.build_shared_library([src / "p.c", src / "p_simd.c"], source_flags={"p_simd.c": ("-O1",)})
    assert batch != simd and sorted(compiled) == ["p.c", "p_batch.c", "p_simd.c"]  # a library's compile at once
    # A changed header: every object that includes it, directly or not, is compiled again.
    (src / "p.h").write_text("#define P_K 3.0\ndouble p_f(double x);\n")
    compiled.clear()
    c_runtime.build_shared_library([src / "p.c", src / "p_simd.c"], source_flags={"p_simd.c": ("-O1",)})
    assert sorted(compiled) == ["p.c", "p_simd.c"]
    # Other flags for p.c: another object.
    compiled.clear()
    c_runtime.build_shared_library([src / "p.c", src / "p_batch.c"], extra_flags=("-DQ=1",))
    assert sorted(compiled) == ["p.c", "p_batch.c"]
    # Another optimisation (QUADGEN_HOST_OPT): other objects and another library, each level's own.
    others = [level for level in c_runtime.HOST_OPTIMIZATIONS if level != c_runtime.host_optimization()][:2]
    libraries = {batch}
    for level in others:
        compiled.clear()
        libraries.add(c_runtime.build_shared_library([src / "p.c", src / "p_batch.c"], optimization=level))
        assert sorted(compiled) == ["p.c", "p_batch.c"], level
    assert len(libraries) == 3
    # An include the key cannot follow: no object cache for that source.
    (src / "p_simd.c").write_text('#define H "p_simd.h"\n#include H\ndouble p_simd(double x) { return p_f(x); }\n')
    for _ in range(2):
        compiled.clear()
        (src / "p_simd.c").write_text((src / "p_simd.c").read_text() + "\n")  # another library each time
        c_runtime.build_shared_library([src / "p.c", src / "p_simd.c"])
        assert compiled == ["p_simd.c"]


def test_a_library_compiled_at_once_names_its_first_source_that_fails(tmp_path, monkeypatch):
    """The objects of one library compile at once (a compiler per core): where two fail, the
    one-line error names the first of them in the library's order, with its compiler's first line."""
    monkeypatch.setenv("QUADGEN_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "src"
    src.mkdir()
    for name, body in (("p", "double p_f(double x) { return x; }"), ("q", "double q_f(double x) { return x }")):
        (src / f"{name}.h").write_text(f"double {name}_f(double x);\n")
        (src / f"{name}.c").write_text(f'#include "{name}.h"\n{body}\n')
    with pytest.raises(QuadgenError, match=r"^\S*/q\.c: C compilation failed with \S+: \S*/q\.c") as info:
        c_runtime.build_shared_library([src / "p.c", src / "q.c"])
    assert "\n" not in str(info.value)
    (src / "p.c").write_text('#include "p.h"\ndouble p_f(double x) { return x }\n')
    with pytest.raises(QuadgenError, match=r"^\S*/p\.c: C compilation failed with \S+: \S*/p\.c"):
        c_runtime.build_shared_library([src / "p.c", src / "q.c"])


def _fresh_copy(built, tmp_path, monkeypatch, simd_tail: str = "\n"):
    """The default build's folder copied with ``simd_tail`` appended to its P_simd.c, and a new
    compile cache: (the folder, the kwargs of its CModel)."""
    import shutil

    from quadgen.codegen.linearize import error_states

    result, _ = built()
    folder = tmp_path / "generated"
    shutil.copytree(result.out_dir, folder)
    with open(folder / "quadrotor_simd.c", "a") as f:
        f.write(simd_tail)
    monkeypatch.setenv("QUADGEN_CACHE", str(tmp_path / "cache"))
    model = result.functions.model
    kwargs = dict(n_params=len(model.parameters), n_error=len(error_states(model)))
    return folder, (folder / "quadrotor.c", "quadrotor", "double", model.nx, model.nu), kwargs


def test_the_vector_kernel_compiles_beside_the_plant_for_a_caller_that_batches(built, tmp_path, monkeypatch):
    """CModel(prefetch_simd=True), as quadgen build's verification makes it, compiles P_simd.c's
    object while P.c and P_batch.c compile; its first batch then links and compiles nothing, and
    gives the numbers of a CModel that compiled the kernel on that batch."""
    folder, args, kwargs = _fresh_copy(built, tmp_path, monkeypatch)
    compiled = _compiled_sources(monkeypatch)
    early = CModel(*args, **kwargs, prefetch_simd=True)
    early._simd_prefetch.join()
    assert sorted(compiled) == ["quadrotor.c", "quadrotor_batch.c", "quadrotor_simd.c"]
    compiled.clear()
    path = early.simd_path  # loads P_simd.c's library
    assert compiled == [] and path in ("avx2", "scalar")
    late = CModel(*args, **kwargs)
    result, _ = built()
    x0 = np.tile(result.trim.x, (5, 1))
    x0[:, 6] += np.linspace(-0.1, 0.1, 5)
    u = np.tile(result.trim.u, (5, 20, 1))
    np.testing.assert_array_equal(early.simulate_batch(x0, u, 1e-3)[0], late.simulate_batch(x0, u, 1e-3)[0])


def test_a_vector_kernel_that_fails_to_compile_beside_the_plant_fails_in_one_line_on_the_first_batch(
    built, tmp_path, monkeypatch
):
    folder, args, kwargs = _fresh_copy(built, tmp_path, monkeypatch, "this is not C;\n")
    c = CModel(*args, **kwargs, prefetch_simd=True)  # the plant's library is fine
    c._simd_prefetch.join()
    with pytest.raises(QuadgenError, match=r"quadrotor_simd\.c: C compilation failed with .*error") as info:
        _ = c.simd_path
    assert "\n" not in str(info.value)


def test_a_verification_is_shared_only_for_the_same_input_and_a_failure_is_never_recorded(built, monkeypatch):
    """The tests' verify_c once per input (conftest.py's _verify_once): a second check of the
    same C, CasADi functions, trim and points takes the first's result without comparing
    anything; other points are another input, checked in full; a CModel whose method a test has
    replaced is checked afresh, and refused as often as it is checked."""
    from quadgen.codegen import build as build_module

    result, cmodel = built()
    dt = build_module.verify_dt(result.linear, 1)
    assert build_module.verify_c(cmodel, result.functions, result.trim, n=3, dt=dt) == 3
    compared = []
    batches = build_module.verify_batches
    monkeypatch.setattr(build_module, "verify_batches", lambda *args: compared.append(batches(*args)))
    assert build_module.verify_c(cmodel, result.functions, result.trim, n=3, dt=dt) == 3 and compared == []
    assert build_module.verify_c(cmodel, result.functions, result.trim, n=2, dt=dt) == 2 and len(compared) == 1
    dynamics = CModel.dynamics
    monkeypatch.setattr(CModel, "dynamics", lambda self, x, u: dynamics(self, x, u) * (1 + 1e-9))
    for _ in range(2):
        with pytest.raises(QuadgenError, match=r"disagrees with CasADi in dynamics\b"):
            build_module.verify_c(cmodel, result.functions, result.trim, n=3, dt=dt)


# --- the host optimisation -------------------------------------------------------------------------
# The suite's host libraries are at -O1 (conftest.py); the shipped -O3 on the covering set of the
# configurations (tests/helpers.py) and the fast lane's airframe.
SHIPPED_OPT_CONFIGS = [
    *(dict(c, real="double") for c in (*COVERING_CONFIGURATIONS, *AIRFRAME_FAST)),
    dict(COVERING_CONFIGURATIONS[1], real="float"),
    dict(next(c for c in AIRFRAME_COVERING if c["preset"] == "hframe"), real="float"),
]


@pytest.mark.parametrize("config", first_fast(SHIPPED_OPT_CONFIGS, c_config_id))
def test_the_shipped_optimisation_builds_verifies_and_equals_the_suites(built, config, tmp_path, monkeypatch):
    """``quadgen build`` at the default -O3 compiles cleanly under the warning flags (some of
    gcc's warnings need -O2 or more), verifies every emitted function against CasADi (its own
    check, P_simd.c's paths included), and its plant computes the same bits as the suite's
    (-O1 unless the run sets QUADGEN_HOST_OPT; a level that reordered floating point would
    differ): dynamics, step, Jacobian and the host batch at 64 random operating points."""
    suite_result, suite_c = built(**config)
    level = c_runtime.host_optimization()  # conftest.py sets -O1 where the run has not set a level
    assert suite_c.optimization == level
    if level == "-O3":
        pytest.skip("the suite's own builds are at the shipped -O3")
    monkeypatch.delenv("QUADGEN_HOST_OPT")
    out = tmp_path / "generated"
    result = build(suite_result.functions.model.params, out)
    assert result.verified_points > 0
    for name in ("quadrotor.c", "quadrotor_batch.c"):
        assert (out / name).read_bytes() == (suite_result.out_dir / name).read_bytes()
    shipped = CModel.from_folder(out)
    assert shipped.optimization == "-O3" and shipped.library_path != suite_c.library_path
    xs, us = random_operating_points(result.functions, result.trim, 64, seed=7)
    dt = 0.5 * min(result.linear.max_stable_dt, 0.01)
    for x, u in zip(xs, us):
        np.testing.assert_array_equal(shipped.dynamics(x, u), suite_c.dynamics(x, u))
        np.testing.assert_array_equal(shipped.step(x, u, dt), suite_c.step(x, u, dt))
        for got, want in zip(shipped.jacobian(x, u), suite_c.jacobian(x, u)):
            np.testing.assert_array_equal(got, want)
    inputs = np.repeat(us[:, None, :], 20, axis=1)
    (got, got_status), (want, want_status) = (
        c.simulate_batch(xs, inputs, dt, path="batch") for c in (shipped, suite_c)
    )
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_status, want_status)


@pytest.mark.parametrize("level", ["-O2", " -Os "])
def test_the_host_optimisation_is_read_from_the_environment(level, monkeypatch):
    monkeypatch.setenv("QUADGEN_HOST_OPT", level)
    assert c_runtime.host_optimization() == level.strip()
    monkeypatch.setenv("QUADGEN_HOST_OPT", "")
    assert c_runtime.host_optimization() == "-O3"


def test_a_bad_host_optimisation_is_one_line_with_exit_status_2_and_nothing_lost(built, tmp_path, monkeypatch, capsys):
    """``quadgen build`` with QUADGEN_HOST_OPT=-O9 over a previous build: one line naming the
    variable and the value, exit status 2, no traceback, and the previous build as it was."""
    import shutil

    from quadgen.sims.cli import main

    out = tmp_path / "generated"
    shutil.copytree(built()[0].out_dir, out)
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    monkeypatch.setenv("QUADGEN_HOST_OPT", "-O9")
    assert main(["build", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == "quadgen: error: $QUADGEN_HOST_OPT: '-O9' is not one of -O0, -O1, -O2, -O3, -Os\n"
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    assert sorted(f.name for f in tmp_path.iterdir()) == ["generated"]  # no staging folder left
