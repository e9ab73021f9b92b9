"""Two regimes in one swarm: the regime-mix step's rows against independent evaluations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines import FeedbackSwitching, IndividualSwitching
from sacrifice_env import make_config
from sacrifice_env.evaluate import evaluate

FIELDS = {"T": 200.0}
POOL = (1.0, 0.005, 0.015)  # a feedback rule that keeps a pool at r_int = 1


def test_the_mix_step_ends_at_the_two_rules_and_prices_the_split(tmp_path):
    from experiments import mix
    from experiments.learned import EVAL_SEED

    rows = mix.mix(tmp_path, runs=64, shares=(0.0, 0.5, 1.0), points=(1.0,), fields=FIELDS,
                   pool=POOL)
    assert [r["share_individual"] for r in rows] == [0.0, 0.5, 1.0]
    assert {r["policy"] for r in rows} == {"mixture"}  # no policies folder: no generalist
    cfg = make_config("meanfield", r_int=1.0, **FIELDS)
    # share 1: every robot switches individually, a rule that draws nothing; the feedback
    # rule's draws come from the policy's generator and its actions are all discarded, so
    # the environment's draws and the run are individual switching's own, to the bit
    alone = evaluate(IndividualSwitching(), cfg, 64, seed=EVAL_SEED).steady
    assert rows[2]["steady_mean"] == pytest.approx(alone.mean(), rel=1e-12)
    assert rows[2]["pl"] < 0.1  # individual switchers never stay PLs
    # share 0: the feedback rule, on policy draws shifted by the split's: the same
    # distribution, within four standard errors of the difference of two 64-run means
    pool = evaluate(FeedbackSwitching(*POOL), cfg, 64, seed=EVAL_SEED).steady
    se = math.hypot(np.std(pool, ddof=1), rows[0]["steady_std"]) / math.sqrt(64)
    assert abs(rows[0]["steady_mean"] - pool.mean()) < 4 * se
    # which has power: the two rules' means are further apart than that
    assert abs(rows[0]["steady_mean"] - rows[2]["steady_mean"]) > 4 * se
    # each row's ratio is to the analytic optimum, and the straight line joins the ends
    for r in rows:
        assert r["over_optimum"] == pytest.approx(r["steady_mean"] / r["optimum"])
        assert r["pl"] + r["pl_dagger"] + r["lost_dr"] <= cfg.N + 1e-9
    assert rows[1]["straight_line"] == pytest.approx(
        (rows[0]["over_optimum"] + rows[2]["over_optimum"]) / 2)
    assert (tmp_path / "mix.csv").exists() and (tmp_path / "mix.png").stat().st_size > 0
    section = "\n".join(mix.readme_section(tmp_path))
    assert "| 1 | 0.5 |" in section and f"{rows[1]['over_optimum']:.3f}" in section
    assert "switch_rate=1 dr_below=0.005 pl_below=0.015" in (tmp_path / "mix.csv").read_text()


def test_the_mix_step_sets_each_generalist_seed_beside_the_mixed_swarms(tmp_path):
    from conftest import committed_policies

    from experiments import mix
    from experiments.learned import EVAL_SEED
    from train.policy import LearnedPolicy

    name = "mappo_meanfield_general_seed1.pt"
    policies = committed_policies(tmp_path / "policies", name)
    fields = {"T": 20.0}
    rows = mix.mix(tmp_path, runs=3, shares=(0.0, 1.0), points=(0.5, 1.0), fields=fields,
                   pool=POOL)
    learned = [r for r in rows if r["policy"] == "generalist"]
    assert [(r["r_int"], r["training_seed"]) for r in learned] == [(0.5, "1"), (1.0, "1")]
    for r in learned:
        cfg = make_config("meanfield", r_int=r["r_int"], **fields)
        alone = evaluate(LearnedPolicy(policies / name), cfg, 3, seed=EVAL_SEED)
        assert r["steady_mean"] == pytest.approx(alone.steady.mean(), rel=1e-12)
        assert r["pl"] == pytest.approx(alone.steady_occupancy[3] * cfg.N, rel=1e-12)
        assert math.isnan(r["share_individual"]) and math.isnan(r["straight_line"])
    section = "\n".join(mix.readme_section(tmp_path))
    first = learned[0]
    assert "| r_int | training seed |" in section
    assert (f"| 0.5 | 1 | {first['steady_mean']:.4f} ± {first['steady_ci95']:.4f} | "
            f"{first['over_optimum']:.3f} | {first['pl']:.2f} |") in section
    # with no share between the ends there is nothing to summarise
    assert "below the straight line" not in section


@pytest.mark.parametrize("bad, message", [
    (dict(shares=(0.0, 0.5)), "must include 0 and 1"),
    (dict(shares=(0.0, 1.5, 1.0)), r"share=1.5 out of range: must be a float in \[0, 1\]"),
    (dict(runs=0), r"runs=0 out of range: must be an int >= 1"),
    (dict(points=(-1.0,)), "r_int"),
    (dict(pool=(1.0, -0.1, 0.015)), r"dr_below=-0.1 out of range"),
])
def test_the_mix_step_refuses_bad_arguments_before_it_writes(tmp_path, bad, message):
    from experiments import mix

    arguments = dict(runs=2, shares=(0.0, 1.0), points=(1.0,), fields=FIELDS, pool=POOL) | bad
    with pytest.raises(ValueError, match=message):
        mix.mix(tmp_path, **arguments)
    assert not (tmp_path / "mix.csv").exists()


def test_mix_is_a_reproduce_step():
    from experiments.reproduce import STEPS

    assert "mix" in STEPS
