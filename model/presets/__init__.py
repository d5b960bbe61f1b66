"""The shipped parameter presets (TOML), found without reading them (no pint, no SymPy)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

DEFAULT_PRESET = "paper"


def preset_path(name: str = DEFAULT_PRESET) -> Path:
    """Path of the shipped preset ``name`` (default: the paper's Tables I-III)."""
    return Path(str(resources.files(__name__).joinpath(f"{name}.toml")))


def preset_names() -> tuple[str, ...]:
    """The shipped presets (``aero``, ``paper``), sorted."""
    return tuple(
        sorted(f.name.removesuffix(".toml") for f in resources.files(__name__).iterdir() if f.name.endswith(".toml"))
    )
