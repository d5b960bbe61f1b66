"""The test lanes (helpers.sweep, conftest.py): the fast lane's covering sets, the whole suite's
pairwise covering sets and the exhaustive lane."""

import itertools

import pytest

from helpers import (
    AIRFRAME_CONFIGURATIONS,
    AIRFRAME_COVERING,
    AIRFRAME_FAST,
    AIRFRAME_SUITE_CONFIGURATIONS,
    ALL_CONFIGURATIONS,
    C_CONFIGS,
    COVERING_CONFIGURATIONS,
    EXHAUSTIVE_ITEMS,
    REPRESENTATIVE_CONFIGURATION,
    SUITE_CONFIGURATIONS,
    base_config,
    pairwise_covering,
    sweep,
)


def _value_pairs(configs: list[dict]) -> set:
    """Every (key a, its value, key b, its value) of one of ``configs``, over every ordered pair of
    the keys any of them has (a key a configuration lacks: None), computed independently of
    pairwise_covering's own bookkeeping."""
    keys = {k for c in configs for k in c}
    return {(a, repr(c.get(a)), b, repr(c.get(b))) for c in configs for a, b in itertools.permutations(keys, 2)}


@pytest.mark.parametrize(
    ("configs", "seed"),
    [(ALL_CONFIGURATIONS, COVERING_CONFIGURATIONS), (AIRFRAME_CONFIGURATIONS, AIRFRAME_COVERING), (C_CONFIGS, [])],
    ids=["quadrotor", "airframes", "c-from-nothing"],
)
def test_a_pairwise_covering_set_has_every_pair_of_values_its_list_has(configs, seed):
    chosen = pairwise_covering(configs, [*seed, *seed[:1]])  # a seed given twice is taken once
    assert chosen[: len(seed)] == seed and all(c in configs for c in chosen)
    assert len({repr(sorted(c.items())) for c in chosen}) == len(chosen)  # no configuration twice
    assert _value_pairs(chosen) == _value_pairs(configs)
    assert len(chosen) < len(configs)


def test_a_pairwise_covering_set_of_a_full_product_is_near_the_smallest():
    """Three options of 3, 3 and 2 values (18 configurations): the 9 pairs of the first two need 9
    configurations, and greedy reaches a strength-2 covering in at most 10 (measured 9)."""
    product = [dict(a=a, b=b, c=c) for a, b, c in itertools.product("xyz", "pqr", (0, 1))]
    chosen = pairwise_covering(product, [])
    assert _value_pairs(chosen) == _value_pairs(product)
    assert 9 <= len(chosen) <= 10


def test_a_seed_outside_the_configurations_is_refused():
    with pytest.raises(AssertionError, match="a seed outside"):
        pairwise_covering([dict(a=1), dict(a=2)], [dict(a=3)])


def _lanes(params) -> dict:
    lanes = {"fast": [], "suite": [], "exhaustive": []}
    for param in params:
        names = {m.name for m in param.marks}
        assert names in (set(), {"slow"}, {"slow", "exhaustive"}), names
        lanes["exhaustive" if "exhaustive" in names else "suite" if names else "fast"].append(param.values[0])
    return lanes


@pytest.mark.parametrize(
    ("configs", "covering", "suite"),
    [
        (ALL_CONFIGURATIONS, COVERING_CONFIGURATIONS, SUITE_CONFIGURATIONS),
        (ALL_CONFIGURATIONS, REPRESENTATIVE_CONFIGURATION, SUITE_CONFIGURATIONS),
        (C_CONFIGS, COVERING_CONFIGURATIONS, SUITE_CONFIGURATIONS),
        (AIRFRAME_CONFIGURATIONS, AIRFRAME_FAST, AIRFRAME_SUITE_CONFIGURATIONS),
    ],
    ids=["quadrotor", "quadrotor-representative", "c", "airframes"],
)
def test_a_sweep_runs_its_covering_set_fast_a_pairwise_set_in_the_suite_and_the_rest_exhaustive(
    configs, covering, suite
):
    """The fast lane is the covering set, unmarked; the suite adds, marked slow, a pairwise
    covering set that holds the published one (so that the sweeps share their builds), in double
    where the sweep has a precision; the exhaustive lane the rest, marked slow too (-m "not slow"
    never runs it)."""
    lanes = _lanes(sweep(configs, covering=covering))
    assert lanes["fast"] == [c for c in configs if base_config(c) in [base_config(k) for k in covering]]
    in_suite = [base_config(c) for c in lanes["fast"] + lanes["suite"] if c.get("real", "double") == "double"]
    assert all(base_config(c) in in_suite for c in suite)
    assert _value_pairs(lanes["fast"] + lanes["suite"]) == _value_pairs(configs)
    assert lanes["exhaustive"]


def test_the_exhaustive_lane_is_slow_and_runs_only_when_asked(request):
    """Every test marked exhaustive (as collected, conftest.py) is marked slow too; the lane holds
    the sweeps' other configurations and the checks of half a minute or more; a run that does not
    ask for it (--exhaustive, -m naming it, or its node id) has deselected it all."""
    collected = request.config.stash[EXHAUSTIVE_ITEMS]
    assert all("slow" in marks for _, marks in collected), [n for n, m in collected if "slow" not in m]
    functions = {item.nodeid.partition("[")[0] for item in request.session.items}
    functions |= {nodeid.partition("[")[0] for nodeid, _ in collected}
    for name in (
        "tests/test_benchmark.py::test_benchmark_runs_and_baseline_matches",
        "tests/test_identification.py::test_the_95_percent_intervals_hold_the_truth_95_percent_of_the_time",
        "tests/test_c_code.py::test_cppcheck_finds_nothing_unsuppressed[quaternion-voltage-x-L-double-aero]",
        "tests/test_c_code.py::test_c_matches_casadi_at_random_points[",
    ):
        if name.partition("[")[0] in functions:  # (a run of some tests only collects theirs)
            assert any(nodeid.startswith(name) for nodeid, _ in collected), name
    asked = request.config.getoption("exhaustive") or "exhaustive" in (request.config.getoption("markexpr") or "")
    if not asked and not any("::" in arg for arg in request.config.args):
        assert not [item for item in request.session.items if item.get_closest_marker("exhaustive")]
