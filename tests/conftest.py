"""Shared fixtures.  The matplotlib backend is fixed to Agg for every test."""

import os
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")
# Compiled C goes to a cache of this test session, not the user's ~/.cache/quadgen.
os.environ["QUADGEN_CACHE"] = tempfile.mkdtemp(prefix="quadgen-test-cache-")

import itertools  # noqa: E402

import pytest  # noqa: E402

from quadgen.model import build_model, load_parameters  # noqa: E402

ALL_CONFIGURATIONS = [
    dict(rotation=r, inputs=i, frame=f, inductance=ind)
    for r, i, f in itertools.product(("paper", "exact", "quaternion"), ("wrench", "speed", "voltage", "speed_command"),
                                     ("plus", "x"))
    for ind in ((False, True) if i == "voltage" else (False,))
]


def z_after_burn(m: float, g: float, thrust: float, t_burn: float, t: float) -> float:
    """Altitude [m] at t >= t_burn from rest at z = 0: thrust [N] for t_burn [s], then free flight.

    By hand, from eq. (11) at level attitude: a = thrust/m - g during the burn, so
    z(t_burn) = a t_burn^2 / 2 and v(t_burn) = a t_burn; afterwards z'' = -g.
    """
    a = thrust / m - g
    coast = t - t_burn
    return 0.5 * a * t_burn**2 + a * t_burn * coast - 0.5 * g * coast**2


def z16_of_the_paper(params) -> float:
    """The paper's main study: 19.8 N for 2 s, z at 16 s (the paper prints -134.49 m)."""
    return z_after_burn(params["m"], params["g"], 19.8, 2.0, 16.0)


def config_id(c: dict) -> str:
    return f"{c['rotation']}-{c['inputs']}-{c['frame']}" + ("-L" if c["inductance"] else "")


@pytest.fixture(scope="session")
def paper_params():
    return load_parameters()


@pytest.fixture(scope="session")
def model_factory(paper_params):
    cache = {}

    def make(**options):
        key = tuple(sorted(options.items()))
        if key not in cache:
            cache[key] = build_model(paper_params.replace(**options))
        return cache[key]

    return make


def write_params(tmp_path, text: str, name: str = "params.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="session")
def functions_factory(model_factory):
    from quadgen.codegen.functions import build_functions

    cache = {}

    def make(**options):
        key = tuple(sorted(options.items()))
        if key not in cache:
            cache[key] = build_functions(model_factory(**options))
        return cache[key]

    return make
