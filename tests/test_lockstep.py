"""The swarm in lockstep on paper_abm: the cut-short episode, the lockstep itself and the step."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import committed_policies, stub_feedback_search

from baselines import IndividualSwitching
from baselines.feedback import FeedbackSwitching
from sacrifice_env import analytic, make_config
from sacrifice_env.evaluate import evaluate


def test_a_shorter_episode_is_the_longer_one_cut_short():
    from experiments.lockstep import steady_by_length

    # a random rule, so that the claim covers the generators' streams too
    rule = FeedbackSwitching(4.0, math.inf, math.inf)
    cfg = make_config("paper_abm", r_int=3.0, T=30.0)
    short = evaluate(rule, cfg, 3, seed=5)
    long = evaluate(rule, cfg.replace(T=60.0), 3, seed=5)
    cut = steady_by_length(long.nl_fraction, cfg.dt, np.array([30.0, 60.0]))
    assert cut[0] == pytest.approx(short.steady.mean(), rel=1e-12)
    assert cut[1] == pytest.approx(long.steady.mean(), rel=1e-12)
    with pytest.raises(ValueError, match="lengths must lie in"):
        steady_by_length(long.nl_fraction, cfg.dt, np.array([61.0]))


def test_individual_switching_moves_the_swarm_in_lockstep_and_the_window_sees_seven_phases():
    cfg = make_config("paper_abm", r_int=1.0)  # the tables' T = 200 s
    res = evaluate(IndividualSwitching(), cfg, 2, seed=0)
    series = res.nl_fraction
    # every robot in the same state at every step, and both runs alike
    assert set(np.unique(series)) == {0.0, 1.0}
    assert res.steady[0] == res.steady[1]
    t = np.arange(1, len(series) + 1) * cfg.dt
    starts = t[1:][(series[1:] == 1.0) & (series[:-1] == 0.0)]  # productive phases begin
    cycle = np.diff(starts)
    # a cycle is tau_L productive, a step to notice the loss, then tau_p in PL_dagger
    assert cycle == pytest.approx(cfg.tau_L + cfg.tau_p + cfg.dt, abs=1.5 * cfg.dt)
    # the steady window (the last half) holds 7.4 cycles but 7 whole productive phases
    window = cfg.T / 2
    assert window / cycle.mean() == pytest.approx(7.4, abs=0.05)
    inside = ((starts >= window) & (starts + cfg.tau_L <= cfg.T)).sum()
    assert inside == 7
    assert res.steady[0] == pytest.approx(inside * cfg.tau_L / window, abs=2 * cfg.dt / window)
    # where the long-run mean is a cycle's share of productive time, about eq. 6
    long_run = cfg.tau_L / cycle.mean()
    assert long_run == pytest.approx(
        analytic.individual_switching_productivity(cfg.r_L, cfg.tau_p), rel=0.005)
    assert res.steady[0] < 0.95 * long_run


def test_the_lockstep_step_compares_both_lengths_against_the_best_baseline(tmp_path, monkeypatch):
    from experiments import lockstep

    stub_feedback_search(monkeypatch, FeedbackSwitching(4.0, 1.2, 3.2))
    policies = committed_policies(tmp_path / "policies", "mappo_paper_abm_rint3_seed2.pt")
    rows = lockstep.lockstep(tmp_path, policies, runs=2, fields={"T": 40.0}, points=(3.0,),
                             long_T=80.0)
    names = ["individual", "individual_grid", "adaptive", "feedback", "mappo"]
    assert [r["policy"] for r in rows] == [n for n in names for _ in (40.0, 80.0)]
    assert [r["T"] for r in rows] == [40.0, 80.0] * len(names)
    for T in (40.0, 80.0):
        here = {r["policy"]: r for r in rows if r["T"] == T}
        for measure, column in (("steady_mean", "to_best_baseline"),
                                ("episode_mean", "episode_to_best_baseline")):
            best = max(here[n][measure] for n in ("individual", "adaptive", "feedback"))
            for r in here.values():
                assert r[column] == pytest.approx(r[measure] / best)
        assert here["mappo"]["training_seeds"] == "2" and here["mappo"]["runs"] == 2
    # individual switching in lockstep: every run alike, so no spread by either measure
    indiv = next(r for r in rows if r["policy"] == "individual" and r["T"] == 40.0)
    assert indiv["episode_ci95"] == 0.0 and indiv["steady_ci95"] == 0.0
    assert (tmp_path / "lockstep.csv").exists() and (tmp_path / "lockstep.png").exists()
    section = lockstep.readme_section(tmp_path)
    assert sum(line.startswith("| 3 |") for line in section) == len(names)
    assert "T = 40 s | / best | T = 80 s | / best | whole, T = 40 s | / best" in "\n".join(section)


def test_the_lockstep_points_are_the_sweeps_paper_abm_points_below_the_crossover():
    from experiments.lockstep import lockstep_points
    from train.sweep import R_INT

    points = lockstep_points()
    assert points and set(points) <= set(R_INT["paper_abm"])
    for r_int in R_INT["paper_abm"]:
        cfg = make_config("paper_abm", r_int=r_int)
        opt = analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p)
        assert (r_int in points) == (str(opt.strategy) == "individual")
