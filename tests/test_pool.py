"""The size of the pool of PLs: the evaluation's PL-count distribution and the pool step."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import committed_policies, stub_feedback_search

from baselines import FixedModes, IndividualSwitching
from baselines.feedback import FeedbackSwitching
from sacrifice_env import analytic, make_config
from sacrifice_env.evaluate import evaluate
from sacrifice_env.state import AgentState


def test_fixed_modes_hold_exactly_their_pool_at_every_steady_step():
    cfg = make_config("meanfield", r_int=3.0, T=40.0)
    res = evaluate(FixedModes(4), cfg, 6, seed=0)
    assert res.pl_count.shape == (cfg.N + 1,)
    assert res.pl_count[4] == 1.0 and res.pl_count.sum() == 1.0


def test_the_mean_pool_size_is_n_times_the_share_of_robot_steps_in_pl():
    cfg = make_config("meanfield", r_int=3.0, T=400.0)
    res = evaluate(IndividualSwitching(), cfg, 8, seed=1)
    share = res.pl_count
    assert share.sum() == pytest.approx(1.0)
    assert (share > 0).sum() > 1  # robots come and go through PL: the size varies
    # the same swarm-steps counted two ways: by swarm (sizes) and by robot (occupancy)
    mean = share @ np.arange(cfg.N + 1)
    assert mean == pytest.approx(cfg.N * res.steady_occupancy[AgentState.PL], rel=1e-9)


def test_the_pool_step_averages_eq2_over_each_policys_pool_sizes(tmp_path, monkeypatch):
    from experiments import pool

    stub_feedback_search(monkeypatch, FeedbackSwitching(1.0, 0.005, 0.015))
    policies = committed_policies(tmp_path / "policies", "mappo_meanfield_rint3_seed0.pt")
    rows = pool.pool(tmp_path, policies, runs=4, fields={"T": 100.0},
                     points=(("meanfield", 3.0),))
    assert [r["policy"] for r in rows] == ["optimal_fixed", "feedback", "mappo"]
    cfg = make_config("meanfield", r_int=3.0)
    n_best = int(analytic.optimal_fixed_n_pl(cfg.N, cfg.r_L, 3.0))
    fixed = rows[0]
    assert fixed["pl_mean"] == n_best and fixed["pl_sd"] == 0.0 and fixed["curve"] == "eq. 2"
    assert fixed["curve_best"] == pytest.approx(
        analytic.fixed_mode_productivity(cfg.N, n_best, cfg.r_L, 3.0))
    assert fixed["curve_over_sizes"] == pytest.approx(fixed["curve_best"])
    # eq. 2's best integer pool is the most any distribution of pool sizes can average to
    assert all(r["curve_over_sizes"] <= r["curve_best"] + 1e-12 for r in rows)
    assert rows[2]["training_seeds"] == "0" and rows[2]["runs"] == 4
    assert (tmp_path / "pool.csv").exists() and (tmp_path / "pool.png").exists()
    section = pool.readme_section(tmp_path)
    assert sum(line.startswith("| meanfield | 3 |") for line in section) == 3


def test_on_paper_abm_the_pool_is_held_against_the_simulated_fixed_configurations(
        tmp_path, monkeypatch):
    from experiments import pool

    stub_feedback_search(monkeypatch, FeedbackSwitching(1.0, 0.025, 0.15))
    fields = {"T": 20.0, "N": 10}
    rows = pool.pool(tmp_path, tmp_path / "none", runs=3, fields=fields,
                     points=(("paper_abm", 10.0),))
    assert [r["policy"] for r in rows] == ["best_fixed_sim", "feedback"]
    cfg = make_config("paper_abm", r_int=10.0, **fields)
    curve = pool.fixed_curve(cfg)
    fixed = rows[0]
    # the fixed row is the simulation's best N_PL, held at every step, and the curve's value
    # there is that search's own simulation of it (other runs than the evaluation's)
    assert fixed["n_pl_best"] == int(curve.argmax())
    assert fixed["curve"] == "simulated fixed" and fixed["pl_sd"] == 0.0
    assert fixed["pl_mean"] == fixed["n_pl_best"]
    assert fixed["curve_best"] == pytest.approx(curve.max())
    assert fixed["curve_over_sizes"] == pytest.approx(curve.max())
    # eq. 2 is not paper_abm's model: the simulated curve differs from it
    eq2 = analytic.fixed_mode_productivity(cfg.N, np.arange(cfg.N + 1), cfg.r_L, 10.0)
    assert np.abs(curve - eq2).max() > 0.02
    assert all(r["curve_over_sizes"] <= r["curve_best"] + 1e-12 for r in rows)


def test_the_pool_points_are_the_sweeps_points_above_the_crossover():
    from experiments.pool import pool_points
    from train.sweep import R_INT

    points = pool_points()
    assert {p for p, _ in points} == {"meanfield", "paper_abm"}
    for preset in ("meanfield", "paper_abm"):
        for r_int in R_INT[preset]:
            cfg = make_config(preset, r_int=r_int)
            opt = analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p)
            assert ((preset, r_int) in points) == (str(opt.strategy) == "fixed")
