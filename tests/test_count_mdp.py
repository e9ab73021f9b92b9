"""The certified optimum of the meanfield count MDP (sacrifice_env.count_mdp): exact
values of known policies, a brute-force check at small N, the certificate, and the
structure of the optimal policy on each side of the crossover."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sacrifice_env.analytic import (analytic_optimum, fixed_mode_productivity,
                                    individual_switching_productivity, optimal_fixed_n_pl)
from sacrifice_env.count_mdp import CountMDP, _index, certified_optimum, count_states

R_L, TAU_P = 0.04, 100.0  # Fig. 4's parameters


def test_states_are_every_count_split_in_index_order():
    for N in (1, 4, 9):
        states = count_states(N)
        assert len(states) == math.comb(N + 3, 3) and (states.sum(axis=1) == N).all()
        assert len({tuple(s) for s in states}) == len(states)
        idx = _index(N, states[:, 0], states[:, 1], states[:, 2])
        assert np.array_equal(idx, np.arange(len(states)))


def test_too_many_states_is_refused_with_the_size():
    with pytest.raises(ValueError, match=r"N=400 gives .* count states.*N <= 225"):
        count_states(400)


@pytest.mark.parametrize("r_int, n_pl", [(1.0, 11), (3.0, 9), (0.3, 13), (100.0, 2)])
def test_a_frozen_pl_count_gives_eq_2_exactly(r_int, n_pl):
    mdp = CountMDP(30, R_L, r_int, TAU_P)
    never = np.arange(len(mdp.states))  # every state keeps its counts: no switch at all
    gain = mdp.policy_gain(never, (30 - n_pl, 0, 0, n_pl))
    assert gain == pytest.approx(float(fixed_mode_productivity(30, n_pl, R_L, r_int)),
                                 abs=1e-10)


def test_individual_switching_gives_r_p_over_r_p_plus_r_L():
    mdp = CountMDP(30, R_L, 1.0, TAU_P)
    n, l, d, p = mdp.states.T
    individual = _index(30, n + p, 0 * l, d + l)  # PLs back at once, lost DRs to PL_dagger
    gain = mdp.policy_gain(individual, (30, 0, 0, 0))
    assert gain == pytest.approx(float(individual_switching_productivity(R_L, TAU_P)), abs=1e-10)


@pytest.mark.parametrize("r_int", [0.01, 0.7, 1.0, 3.0, 100.0])
def test_the_certified_optimum_bounds_every_known_strategy(r_int):
    sol = certified_optimum(30, R_L, r_int, TAU_P)
    assert sol.lower <= sol.gain <= sol.upper and sol.upper - sol.lower < 1e-7
    n_int = int(optimal_fixed_n_pl(30, R_L, r_int))
    known = max(float(fixed_mode_productivity(30, n_int, R_L, r_int)),
                float(individual_switching_productivity(R_L, TAU_P)))
    assert sol.upper >= known - 1e-12
    # the mean-field family's optimum relaxes N_PL to a real number, which no swarm can
    # realise: the certified optimum may sit below it, by less than a part in a thousand
    family = float(analytic_optimum(30, R_L, r_int, TAU_P).productivity)
    assert sol.upper <= family + 1e-9 and sol.lower >= family - 1e-3


def _brute_force_gain(N, r_L, r_int, tau_p, sweeps=40_000):
    """Relative value iteration with every action listed one by one (no running maxima)."""
    mdp = CountMDP(N, r_L, r_int, tau_p)
    states = [tuple(s) for s in mdp.states]
    index = {s: i for i, s in enumerate(states)}
    actions = []
    for n, l, d, p in states:
        reach = set()
        for c in range(p + 1):  # PLs back to DR, then lost DRs and not-lost DRs to PL_dagger
            for b, a in itertools.product(range(l + 1), range(n + c + 1)):
                reach.add(index[(n + c - a, l - b, d + a + b, p - c)])
        actions.append(np.array(sorted(reach)))
    h = np.zeros(len(states))
    for _ in range(sweeps):
        W = mdp.reward + mdp.P @ h
        Th = np.array([W[a].max() for a in actions])
        diff = Th - h
        h = Th - Th[0]
    return diff.min() * mdp.Lambda, diff.max() * mdp.Lambda


@pytest.mark.parametrize("r_int", [0.5, 4.0])
def test_the_solver_agrees_with_brute_force_value_iteration_at_small_n(r_int):
    # faster dynamics than Fig. 4's, so that plain value iteration converges in the test
    low, high = _brute_force_gain(4, 0.3, r_int, 5.0)
    sol = certified_optimum(4, 0.3, r_int, 5.0)
    assert high - low < 1e-9
    assert sol.gain == pytest.approx(0.5 * (low + high), abs=1e-8)


def test_the_optimal_policy_below_the_crossover_is_individual_switching():
    sol = certified_optimum(30, R_L, 0.3, TAU_P)
    for state in [(20, 1, 0, 9), (15, 5, 5, 5), (25, 5, 0, 0), (21, 0, 0, 9)]:
        n, l, d, p = state
        # every PL back to DR, every lost DR to PL_dagger, no productive DR sacrificed
        assert sol.action(*state) == (n + p, 0, d + l, 0)


def test_the_optimal_policy_above_the_crossover_keeps_a_pool_of_pls():
    sol = certified_optimum(30, R_L, 3.0, TAU_P)
    pool = int(optimal_fixed_n_pl(30, R_L, 3.0))  # 9
    assert sol.action(30 - pool, 0, 0, pool) == (30 - pool, 0, 0, pool)  # keep the pool
    assert sol.action(29 - pool, 1, 0, pool) == (29 - pool, 1, 0, pool)  # the lost one waits
    assert sol.action(20, 0, 0, 10) == (21, 0, 0, 9)  # a PL beyond the pool goes back
    assert sol.action(25, 5, 0, 0) == (25, 0, 5, 0)  # no PL: the lost DRs sacrifice
    assert sol.action(30, 0, 0, 0) == (30, 0, 0, 0)  # nobody productive is sacrificed


def test_the_cli_prints_the_certified_optimum_beside_the_family_optimum(capsys):
    import json

    from experiments.cli import main

    assert main(["analytic", "--r-int", "0.3", "3", "--certify", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["r_int"] for r in rows] == [0.3, 3.0]
    for r in rows:
        assert r["certified_lower"] <= r["optimum"] + 1e-9
        assert r["certified_upper"] - r["certified_lower"] < 1e-7
    with pytest.raises(SystemExit):
        main(["analytic", "--N", "400", "--certify"])
    assert "count states" in capsys.readouterr().err
