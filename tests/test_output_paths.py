"""Nothing a user owns is ever deleted: the build's output folder, and every output path of every
command checked before any work (codegen/output_paths.py, sims/cli.py)."""

import argparse
import os
import subprocess
from pathlib import Path

import pytest

from quadgen.codegen.output_paths import MANIFEST
from quadgen.model.presets import preset_path
from quadgen.sims import cli
from quadgen.sims.cli import build_parser, main


def snapshot(root: Path) -> dict:
    """Every entry under ``root`` with its bytes (files) or None (folders)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = None
        for f in filenames:
            path = os.path.join(dirpath, f)
            out[os.path.relpath(path, root)] = Path(path).read_bytes()
    return out


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("quadgen: error: ") and "Traceback" not in err, err
    assert "  " not in err.strip(), err
    return err.strip()


@pytest.fixture(scope="module")
def previous_build(tmp_path_factory):
    """A folder written by ``quadgen build`` (the default preset), and its snapshot."""
    out = tmp_path_factory.mktemp("previous") / "generated"
    assert main(["build", "--out", str(out)]) == 0
    return out, snapshot(out)


def copy_tree(source: Path, target: Path) -> Path:
    target.mkdir(parents=True)
    for name in os.listdir(source):
        (target / name).write_bytes((source / name).read_bytes())
    return target


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if a command starts its work (every command first reads its parameters)."""

    def refuse(args):
        raise AssertionError("the command started its work before refusing its output path")

    monkeypatch.setattr(cli, "_load", refuse)


# --- the build's output folder ------------------------------------------------------------------
def test_build_refuses_the_root_of_a_git_clone(tmp_path, capsys, monkeypatch, no_work):
    clone = tmp_path / "clone"
    clone.mkdir()
    (clone / "README.md").write_text("mine\n")
    subprocess.run(["git", "init", "-q", str(clone)], check=True)
    before = snapshot(clone)
    monkeypatch.chdir(clone)
    assert main(["build", "--out", "."]) == 2
    err = one_line_error(capsys)
    assert str(clone) in err and ("'.git'" in err or "'README.md'" in err)
    assert snapshot(clone) == before


def test_build_refuses_a_folder_with_a_users_file(tmp_path, capsys, no_work):
    out = tmp_path / "mine"
    (out / "src").mkdir(parents=True)
    (out / "notes.txt").write_text("my notes")
    (out / "src" / "main.c").write_text("int main(void) { return 0; }\n")
    before = snapshot(out)
    assert main(["build", "--out", str(out)]) == 2
    err = one_line_error(capsys)
    assert "'notes.txt'" in err and str(out) in err
    assert snapshot(out) == before


def test_build_refuses_a_previous_build_with_one_extra_file(previous_build, tmp_path, capsys, no_work):
    out = copy_tree(previous_build[0], tmp_path / "generated")
    (out / "my_wrapper.c").write_text("/* mine */\n")
    before = snapshot(out)
    assert main(["build", "--out", str(out)]) == 2
    assert "'my_wrapper.c'" in one_line_error(capsys)
    assert snapshot(out) == before


def test_build_refuses_a_previous_build_with_an_edited_file(previous_build, tmp_path, capsys, no_work):
    out = copy_tree(previous_build[0], tmp_path / "generated")
    with open(out / "quadrotor.c", "a") as f:
        f.write("/* my fix */\n")
    before = snapshot(out)
    assert main(["build", "--out", str(out)]) == 2
    err = one_line_error(capsys)
    assert "'quadrotor.c'" in err and "changed" in err
    assert snapshot(out) == before


def test_build_replaces_a_previous_build(previous_build, tmp_path, capsys):
    """The new build is the old one for the same file; for another vehicle it differs."""
    out = copy_tree(previous_build[0], tmp_path / "generated")
    params = tmp_path / "float.toml"
    params.write_text(preset_path().read_text().replace('real = "double"', 'real = "float"'))
    assert main(["build", "--params", str(params), "--out", str(out)]) == 0
    after = snapshot(out)
    assert sorted(after) == sorted(previous_build[1])
    assert after["quadrotor.h"] != previous_build[1]["quadrotor.h"] and b"typedef float" in after["quadrotor.h"]
    assert sorted(os.listdir(tmp_path)) == ["float.toml", "generated"]  # no staging or old copy left
    capsys.readouterr()
    assert main(["build", "--out", str(out)]) == 0  # and back: the float build is an earlier build too
    assert snapshot(out) == previous_build[1]


def test_manifest_lists_every_file_with_its_sha256(previous_build):
    import hashlib
    import json

    out, files = previous_build
    manifest = json.loads(files[MANIFEST])
    assert sorted(manifest["files"]) == sorted(n for n in files if n != MANIFEST)
    for name, digest in manifest["files"].items():
        assert hashlib.sha256(files[name]).hexdigest() == digest


def test_build_replaces_a_build_of_quadgen_0_1(previous_build, tmp_path):
    """0.1 wrote no manifest; its output is recognised by model.json and its file names."""
    out = copy_tree(previous_build[0], tmp_path / "generated")
    (out / MANIFEST).unlink()
    for name in ("jacobian_p.casadi", "jacobian_params.casadi", "step_p.casadi"):  # written since 0.2
        (out / name).unlink()
    for name in ("quadrotor_batch.c", "quadrotor_batch.h"):  # written since the plant and the batches split
        (out / name).unlink()
    for name in ("quadrotor_simd.c", "quadrotor_simd.h"):  # written since the SIMD batches
        (out / name).unlink()
    assert main(["build", "--out", str(out)]) == 0
    assert snapshot(out) == previous_build[1]


def test_build_creates_a_missing_folder_and_its_parents(tmp_path):
    out = tmp_path / "a" / "b" / "generated"
    assert main(["build", "--out", str(out)]) == 0
    assert (out / MANIFEST).is_file() and (out / "quadrotor.c").is_file()


def test_failed_build_leaves_the_previous_build_untouched(previous_build, tmp_path, capsys, monkeypatch):
    out = copy_tree(previous_build[0], tmp_path / "generated")
    monkeypatch.setenv("CC", "false")  # a compiler that always fails
    assert main(["build", "--out", str(out)]) == 2
    message = one_line_error(capsys)
    assert "C compilation failed" in message
    assert snapshot(out) == previous_build[1]
    assert sorted(os.listdir(tmp_path)) == ["generated"]  # no staging left behind
    # the message names a copy of the failing source that still exists (the staging is gone)
    named = Path(message.split("quadgen: error: ", 1)[-1].split(": C compilation failed")[0])
    assert named.is_file() and named.read_text() == (out / "quadrotor.c").read_text()


def test_a_cc_that_is_not_a_command_is_refused_and_the_build_untouched(previous_build, tmp_path, capsys, monkeypatch):
    """$CC names the compiler: one that PATH does not have is one line and exit 2, not passed over
    for cc (a build with another compiler than the one asked for)."""
    out = copy_tree(previous_build[0], tmp_path / "generated")
    monkeypatch.setenv("CC", "no-such-cc")
    assert main(["build", "--out", str(out)]) == 2
    assert one_line_error(capsys) == (
        "quadgen: error: $CC: 'no-such-cc' is not a command on PATH (give one compiler command, e.g. CC=clang)"
    )
    assert snapshot(out) == previous_build[1]


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["png", "svg"])
def test_figures_arrays_and_linearisations_are_mode_0644_whatever_the_umask(fmt, tmp_path, capsys):
    """cli.md: every output is written with mode 0644, the figures, a study's .npz and
    linearize --save's .npz and .mat too (staged beside the file and renamed, as the text
    outputs), under a umask of 077; no staging file is left."""
    old = os.umask(0o077)
    try:
        assert main(["linearize", "--save", str(tmp_path / "lin.npz")]) == 0
        assert main(["linearize", "--save", str(tmp_path / "lin.mat")]) == 0
        assert main(["simulate", "tilt", "--out", str(tmp_path / "tilt"), "--format", fmt]) == 0
    finally:
        os.umask(old)
    capsys.readouterr()
    written = [
        tmp_path / "lin.npz",
        tmp_path / "lin.mat",
        tmp_path / "tilt" / "tilt.npz",
        tmp_path / "tilt" / f"tilt.{fmt}",
    ]
    assert {p.name: p.stat().st_mode & 0o777 for p in written} == {p.name: 0o644 for p in written}
    assert sorted(p.name for p in (tmp_path / "tilt").iterdir()) == sorted(["tilt.npz", f"tilt.{fmt}"])


# --- every output option of every command -------------------------------------------------------
def _commands(parser: argparse.ArgumentParser, prefix=()):
    """(argv prefix, parser) of every leaf subcommand."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield list(prefix), parser
        return
    for name, child in subs[0].choices.items():
        yield from _commands(child, (*prefix, name))


OUTPUT_OPTIONS = [(argv, out) for argv, p in _commands(build_parser()) for out in (p.get_default("outputs") or ())]


def test_every_writing_command_declares_its_output():
    """build, linearize and every study write files; each declares the option that says where."""
    declared = {(" ".join(argv), out.flag) for argv, out in OUTPUT_OPTIONS}
    studies = {f"simulate {name} --out" for name in [*cli.STUDIES, "all"]}
    writers = {"build --out", "linearize --save", "export fmu --out", "export px4 --out", "import px4 --out"}
    writers |= {"identify --out", "identify --synthesize"}
    assert writers | {"export rotorpy --out"} | studies == {f"{a} {f}" for a, f in declared}


def _unwritable(tmp_path: Path) -> Path:
    """A folder no one can create a file in: root ignores permission bits, /sys refuses root."""
    if os.geteuid() == 0:
        return Path("/sys/quadgen-test")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    return locked / "inside"


def _cases(kind: str, suffixes: tuple[str, ...]):
    """(case name, make(tmp_path) -> path, fragment of the message)."""
    good = suffixes[0] if suffixes else ""
    bad = next(s for s in (".csv", ".bin") if s not in suffixes)
    cases = [
        ("unwritable place", lambda t: _unwritable(t) / f"out{good}", "cannot write in"),
        ("a file where a folder is needed on the way", lambda t: t / "afile" / f"out{good}", "is a file, not a folder"),
    ]
    if kind == "file":
        cases += [
            ("an existing folder where a file is needed", lambda t: t / f"adir{good}", "is a folder, not a file"),
            ("an unsupported suffix", lambda t: t / f"out{bad}", f"'{bad}' is not supported"),
        ]
        if "" not in suffixes:  # a PX4 airframe file has no suffix
            cases.append(("no suffix", lambda t: t / "out", "no suffix is not supported"))
    else:
        cases += [("an existing file as the folder", lambda t: t / "afile", "exists and is not a folder")]
    return cases


# The positional arguments a command needs besides its output (an input file).
POSITIONAL = {"import px4": [str(Path(__file__).parent / "data" / "px4" / "4001_quad_x")]}
TABLE = [
    (argv + POSITIONAL.get(" ".join(argv), []), out, name, make, fragment)
    for argv, out in OUTPUT_OPTIONS
    for name, make, fragment in _cases(out.kind, out.suffixes)
]


@pytest.mark.parametrize(
    "argv,out,case,make,fragment", TABLE, ids=[f"{' '.join(a)} {o.flag}: {c}" for a, o, c, _, _ in TABLE]
)
def test_bad_output_path_is_one_line_and_writes_nothing(argv, out, case, make, fragment, tmp_path, capsys, no_work):
    (tmp_path / "afile").write_text("mine")
    (tmp_path / f"adir{out.suffixes[0] if out.suffixes else ''}").mkdir()
    path = make(tmp_path)
    before = snapshot(tmp_path)
    assert main([*argv, out.flag, str(path)]) == 2
    err = one_line_error(capsys)
    assert fragment in err and out.flag in err, err
    assert snapshot(tmp_path) == before


def test_save_creates_missing_folders(tmp_path, capsys):
    import numpy as np

    target = tmp_path / "new" / "deeper" / "lin.npz"
    assert main(["linearize", "--save", str(target)]) == 0
    assert sorted(np.load(target, allow_pickle=False).files) >= ["A", "B"]


@pytest.mark.parametrize(
    "argv",
    [
        ["build", "--out", ""],
        ["simulate", "tilt", "--out", ""],
        ["linearize", "--save", ""],
        ["export", "fmu", "--out", ""],
    ],
)
def test_an_empty_output_path_is_refused(argv, capsys):
    """``Path("")`` is the current folder: an empty --out must not act on it."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'': the path is empty" in err


def test_the_same_file_gives_the_same_bytes_however_its_path_is_written(tmp_path, monkeypatch):
    """The banner and model.json name the file by its name and sha256, never by the path as
    typed: a relative and an absolute path to one file build byte-identical folders."""
    folder = tmp_path / "vehicles"
    folder.mkdir()
    (folder / "my.toml").write_text(preset_path().read_text().replace("m = 0.53", "m = 0.6", 1))
    monkeypatch.chdir(folder)
    assert main(["build", "--params", "my.toml", "--out", str(tmp_path / "relative"), "--json"]) == 0
    assert main(["build", "--params", str(folder / "my.toml"), "--out", str(tmp_path / "absolute"), "--json"]) == 0
    relative, absolute = tmp_path / "relative", tmp_path / "absolute"
    names = sorted(p.name for p in relative.iterdir())
    assert names == sorted(p.name for p in absolute.iterdir())
    for name in names:
        assert (relative / name).read_bytes() == (absolute / name).read_bytes(), name
    header = (relative / "quadrotor.h").read_text()
    assert "Generated by quadgen from my.toml (sha256" in header and str(tmp_path) not in header
