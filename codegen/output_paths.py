"""Where quadgen may write: checks made before any work, and the manifest of a build folder.

One rule for every output path of every command (docs/reference/cli.md, "Output paths"):

* a missing folder on the way is created, when the output is written, not before;
* the nearest existing ancestor must be a folder that quadgen can write into (probed by
  creating and removing a temporary file, which also works for root on a read-only place);
* a path that must be a folder may not be an existing file, and a path that must be a file
  may not be an existing folder; a file's suffix must be one the writer supports;
* ``quadgen build`` replaces its output folder as a whole, so it only writes into a folder that
  is absent, empty, or the output of an earlier build: a folder whose every entry is listed
  in the build's manifest (``quadgen-manifest.json``, the file names and their sha256) and
  unchanged since (a 0.1 build, which wrote no manifest, is recognised by its model.json and
  file names).  Anything else is the user's, and the build refuses before it starts.

Every check raises :class:`~quadgen.model.errors.QuadgenError` with one line that names the
option, the path and the reason.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import BinaryIO

from quadgen.model.errors import QuadgenError

MANIFEST = "quadgen-manifest.json"
MANIFEST_FORMAT = 1


def _nearest_existing(path: Path) -> Path:
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    return probe


def _check_creatable(path: Path, option: str) -> None:
    """``path`` is absent: its nearest existing ancestor must be a writable folder."""
    ancestor = _nearest_existing(path.parent)
    if not ancestor.is_dir():
        raise QuadgenError(f"{option} {path}: {ancestor} is a file, not a folder")
    _check_writable_folder(ancestor, path, option)


def _check_writable_folder(folder: Path, path: Path, option: str) -> None:
    try:
        fd, probe = tempfile.mkstemp(prefix=".quadgen-probe-", dir=folder)
    except OSError as exc:
        raise QuadgenError(f"{option} {path}: cannot write in {folder} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def _given(path: str | Path, option: str) -> Path:
    """``path`` as an absolute path; an empty one is refused (``Path("")`` would be the current folder)."""
    if str(path) == "":
        raise QuadgenError(f"{option} '': the path is empty")
    return Path(path).absolute()


def check_output_folder(path: str | Path, option: str = "--out") -> Path:
    """A folder that files will be added to (figures): absent, or an existing writable folder."""
    path = _given(path, option)
    if path.exists():
        if not path.is_dir():
            raise QuadgenError(f"{option} {path}: exists and is not a folder")
        _check_writable_folder(path, path, option)
    else:
        _check_creatable(path, option)
    return path


def check_output_file(path: str | Path, suffixes: Iterable[str], option: str) -> Path:
    """A file to be written: a supported suffix, not a folder, its folder writable or creatable."""
    path = _given(path, option)
    suffixes = tuple(suffixes)
    if path.suffix not in suffixes:
        shown = f"'{path.suffix}'" if path.suffix else "no suffix"
        raise QuadgenError(f"{option} {path}: {shown} is not supported; use " + " or ".join(suffixes))
    if path.is_dir():
        raise QuadgenError(f"{option} {path}: is a folder, not a file")
    if path.parent.exists():
        if not path.parent.is_dir():
            raise QuadgenError(f"{option} {path}: {path.parent} is a file, not a folder")
        _check_writable_folder(path.parent, path, option)
    else:
        _check_creatable(path, option)
    return path


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def manifest_text(folder: Path, names: Iterable[str]) -> str:
    """The manifest of ``names`` in ``folder``: sorted names and their sha256, no timestamps."""
    files = {name: file_sha256(Path(folder) / name) for name in sorted(names)}
    return json.dumps({"generator": "quadgen", "format": MANIFEST_FORMAT, "files": files}, indent=2) + "\n"


def read_manifest(folder: Path) -> Mapping[str, str] | None:
    """``{name: sha256}`` from the folder's manifest, or None where there is none readable."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    files = data.get("files") if isinstance(data, dict) and data.get("generator") == "quadgen" else None
    if not isinstance(files, dict) or not all(isinstance(v, str) for v in files.values()):
        return None
    return files


# quadgen 0.1 wrote no manifest.  Its output is recognised by its model.json and by these
# names, which are fixed history (0.1's CasADi functions, model.json, P.h and P.c).
_V01_CASADI = ("dynamics", "dynamics_p", "jacobian", "input_stage", "state_stage", "step", "rotor_speeds")


def _v01_build_names(folder: Path) -> frozenset[str] | None:
    try:
        data = json.loads((folder / "model.json").read_text())
        prefix = data["codegen"]["prefix"] if data.get("generator") == "quadgen" else None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not isinstance(prefix, str):
        return None
    return frozenset([*(f"{n}.casadi" for n in _V01_CASADI), "model.json", f"{prefix}.h", f"{prefix}.c"])


def check_build_folder(path: str | Path, option: str = "--out") -> Path:
    """A folder ``quadgen build`` may replace as a whole (see the module docstring).

    Refuses, naming the first entry that quadgen did not write: a folder holding files that
    are not in its manifest (a user's notes, ``.git``, a source tree), a folder without a
    manifest, and a file of the manifest that was changed after the build wrote it.
    """
    path = _given(path, option).resolve()  # a symlink to a folder: the folder it points to is replaced
    if not path.exists():
        _check_creatable(path, option)
        return path
    if not path.is_dir():
        raise QuadgenError(f"{option} {path}: exists and is not a folder")
    entries = sorted(os.listdir(path))
    if entries:
        manifest = read_manifest(path)
        legacy = _v01_build_names(path) if manifest is None else None
        if legacy is not None and set(entries) <= legacy:
            manifest = {e: file_sha256(path / e) for e in entries if (path / e).is_file()}
        if manifest is None:
            first = next((e for e in entries if e != MANIFEST), entries[0])
            raise QuadgenError(
                f"{option} {path}: holds '{first}' and has no {MANIFEST}, so it is not the output "
                "of a quadgen build; quadgen replaces its output folder as a whole, so choose an "
                "empty or new folder"
            )
        for entry in entries:
            if entry == MANIFEST:
                continue
            if entry not in manifest or not (path / entry).is_file():
                raise QuadgenError(
                    f"{option} {path}: holds '{entry}', which quadgen did not write; quadgen "
                    "replaces its output folder as a whole, so move it away or choose another folder"
                )
            if file_sha256(path / entry) != manifest[entry]:
                raise QuadgenError(
                    f"{option} {path}: '{entry}' was changed after quadgen wrote it (its sha256 "
                    f"differs from {MANIFEST}); move it away or choose another folder"
                )
    _check_writable_folder(path.parent, path, option)  # the new build is staged beside it
    return path


def write_text_atomically(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file beside it, renamed over it at the end:
    a failed or interrupted write leaves the previous file as it was.  Missing folders are created."""
    return write_atomically(path, lambda handle: handle.write(text.encode()))


def write_atomically(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Call ``write`` on a binary file beside ``path`` (matplotlib's savefig, NumPy's savez and
    SciPy's savemat take one), then make it mode 0644 like every output and rename it over
    ``path``: a failed or interrupted write leaves the previous file as it was.  Missing folders
    are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, staging = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        os.chmod(staging, 0o644)
        os.replace(staging, path)
    except BaseException:
        Path(staging).unlink(missing_ok=True)
        raise
    return path
