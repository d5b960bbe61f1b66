"""The test lanes (helpers.sweep, conftest.py): the fast lane's covering sets, the whole suite's
pairwise covering sets and the exhaustive lane."""

import itertools

import pytest

from helpers import (
    AIRFRAME_CONFIGURATIONS,
    AIRFRAME_COVERING,
    AIRFRAME_SUITE,
    ALL_CONFIGURATIONS,
    C_CONFIGS,
    COVERING_CONFIGURATIONS,
    EXHAUSTIVE_ITEMS,
    SUITE_CONFIGURATIONS,
    base_config,
    pairwise_covering,
    sweep,
)


def _value_pairs(configs: list[dict]) -> set:
    """Every (key a = value, key b = value) that one of ``configs`` has, the keys in either order:
    counted by pairs of keys, apart from pairwise_covering's own (sorted, combinations)."""
    pairs = set()
    for c in configs:
        for a, b in itertools.permutations(c, 2):
            pairs.add((a, repr(c[a]), b, repr(c[b])))
    return pairs


@pytest.mark.parametrize(
    ("configs", "seed"),
    [(ALL_CONFIGURATIONS, COVERING_CONFIGURATIONS), (AIRFRAME_CONFIGURATIONS, AIRFRAME_COVERING), (C_CONFIGS, [])],
    ids=["quadrotor", "airframes", "c-from-nothing"],
)
def test_a_pairwise_covering_set_has_every_pair_of_values_its_list_has(configs, seed):
    chosen = pairwise_covering(configs, seed)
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


def test_the_whole_suite_sweeps_are_the_published_pairwise_sets():
    assert SUITE_CONFIGURATIONS == pairwise_covering(ALL_CONFIGURATIONS, COVERING_CONFIGURATIONS)
    assert AIRFRAME_SUITE == pairwise_covering(AIRFRAME_CONFIGURATIONS, AIRFRAME_COVERING)
    assert (len(SUITE_CONFIGURATIONS), len(ALL_CONFIGURATIONS)) == (16, 36)  # as helpers.py says
    assert (len(AIRFRAME_SUITE), len(AIRFRAME_CONFIGURATIONS)) == (36, 72)


@pytest.mark.parametrize("configs", [ALL_CONFIGURATIONS, C_CONFIGS], ids=["quadrotor", "c"])
def test_a_sweep_puts_each_configuration_in_one_lane(configs):
    """The fast lane: the covering set; the suite: a pairwise covering set of the sweep; the
    exhaustive lane: the rest, marked slow too (so that -m "not slow" never runs it)."""
    lanes = {"fast": [], "suite": [], "exhaustive": []}
    for param in sweep(configs):
        names = {m.name for m in param.marks}
        lane = "exhaustive" if "exhaustive" in names else "suite" if "slow" in names else "fast"
        assert names == {"fast": set(), "suite": {"slow"}, "exhaustive": {"slow", "exhaustive"}}[lane]
        lanes[lane].append(param.values[0])
    covering = [base_config(c) for c in COVERING_CONFIGURATIONS]
    assert [c for c in configs if base_config(c) in covering] == lanes["fast"]
    assert _value_pairs(lanes["fast"] + lanes["suite"]) == _value_pairs(configs)
    assert len(lanes["fast"]) + len(lanes["suite"]) + len(lanes["exhaustive"]) == len(configs)
    assert lanes["exhaustive"]


def test_the_exhaustive_lane_is_slow_and_runs_only_when_asked(request):
    """Every test marked exhaustive (as collected, conftest.py) is marked slow too, so that
    -m "not slow" never runs it; the lane has the sweeps' other configurations and the checks of
    half a minute or more; without --exhaustive, conftest.py has deselected them all."""
    collected = request.config.stash[EXHAUSTIVE_ITEMS]
    assert all("slow" in marks for _, marks in collected), [n for n, m in collected if "slow" not in m]
    modules = {nodeid.split("::")[0] for nodeid, _ in collected}
    modules |= {item.nodeid.split("::")[0] for item in request.session.items}
    for module, name in (
        ("test_benchmark.py", "test_benchmark_runs_and_baseline_matches"),
        ("test_identification.py", "test_the_95_percent_intervals_hold_the_truth_95_percent_of_the_time"),
        ("test_c_code.py", "test_cppcheck_finds_nothing_unsuppressed[quaternion-voltage-x-L-double-aero]"),
        ("test_c_code.py", "test_c_matches_casadi_at_random_points["),
    ):
        if f"tests/{module}" in modules:  # (a run of some modules only collects theirs)
            assert any(name in nodeid for nodeid, _ in collected), name
    running = {item.nodeid for item in request.session.items if item.get_closest_marker("exhaustive")}
    if request.config.getoption("exhaustive"):
        assert running <= {nodeid for nodeid, _ in collected}
    else:
        assert not running
