"""The more-observations step: its rows against independent evaluations."""

from __future__ import annotations

import math

import pytest

from baselines import FeedbackSwitching, RegimeSwitching
from sacrifice_env import make_config
from sacrifice_env.evaluate import evaluate

FIELDS = {"T": 100.0, "observe_corrective": True, "tau_memory": 50.0}
POOLS = {1.0: (1.0, 0.005, 0.015), 3.0: (0.1, 0.01, 0.08)}
GENERALIST = "mappo_meanfield_general_seed1.pt"
GENERALIST_OBS = "mappo_meanfield_general_obs_seed0.pt"


def test_the_observations_step_rows_are_the_policies_own_runs(tmp_path):
    from conftest import committed_policies

    from experiments import observations as obs
    from experiments.learned import EVAL_SEED
    from train.policy import LearnedPolicy

    policies = committed_policies(tmp_path / "policies", GENERALIST, GENERALIST_OBS)
    rows = obs.observations(tmp_path, runs=4, points=(0.5, 3.0), fields=FIELDS, pools=POOLS)
    assert [(r["policy"], r["r_int"]) for r in rows] == [
        (p, r) for r in (0.5, 3.0)
        for p in ("regime", "generalist", "generalist_obs", "regime_gossip")]
    rule = RegimeSwitching({r: FeedbackSwitching(*p) for r, p in POOLS.items()}, obs.CROSSOVER)
    for r in rows:
        cfg = make_config("meanfield", r_int=r["r_int"], **FIELDS)
        if r["policy"] == "regime":
            alone = evaluate(rule, cfg, 4, seed=EVAL_SEED)
        elif r["policy"] == "regime_gossip":
            alone = evaluate(rule, cfg.replace(memory_gossip=True), 4, seed=EVAL_SEED)
        elif r["policy"] == "generalist":
            # it reads the paper's columns, and the options change no dynamics: its runs
            # are those of the paper's config
            plain = make_config("meanfield", r_int=r["r_int"], T=FIELDS["T"])
            alone = evaluate(LearnedPolicy(policies / GENERALIST), plain, 4, seed=EVAL_SEED)
            assert r["training_seed"] == "1"
        else:
            alone = evaluate(LearnedPolicy(policies / GENERALIST_OBS), cfg, 4, seed=EVAL_SEED)
            assert r["training_seed"] == "0"
        assert r["steady_mean"] == pytest.approx(alone.steady.mean(), rel=1e-12)
        assert r["pl"] == pytest.approx(alone.steady_occupancy[3] * cfg.N, rel=1e-12)
        assert r["over_optimum"] == pytest.approx(r["steady_mean"] / r["optimum"])
        assert r["pl"] + r["pl_dagger"] + r["lost_dr"] <= cfg.N + 1e-9
    # one seed a policy: the pooled ratio is that seed's
    table = obs.pooled(rows)
    assert table[("regime", 0.5)][0] == pytest.approx(rows[0]["over_optimum"])
    section = "\n".join(obs.readme_section(tmp_path))
    assert f"| regime | {rows[0]['over_optimum']:.3f} ± " in section
    assert "| generalist_obs |" in section and "| regime_gossip |" in section
    text = (tmp_path / "observations.csv").read_text()
    assert "switch_rate=1 dr_below=0.005 pl_below=0.015" in text and "tau_memory" in text
    assert "'memory_gossip': True" in text
    assert (tmp_path / "observations.png").stat().st_size > 0


def test_a_policy_of_the_wider_observations_refuses_the_papers_config(tmp_path):
    from conftest import committed_policies

    from train.policy import LearnedPolicy

    policies = committed_policies(tmp_path / "policies", GENERALIST_OBS)
    with pytest.raises(ValueError, match="reads the observation columns .*rate_all_memory"):
        evaluate(LearnedPolicy(policies / GENERALIST_OBS), make_config("meanfield", T=20.0), 1)


@pytest.mark.parametrize("kwargs, message", [
    (dict(runs=0), "runs=0 out of range"),
    (dict(points=(-1.0,)), "r_int=-1.0 out of range"),
    (dict(fields={"tau_memory": 0.0}), "tau_memory=0.0 out of range"),
    (dict(pools={1.0: (0.0, 0.1, 0.1)}), "switch_rate=0.0 out of range: must be a finite float > 0"),
    (dict(pools={math.nan: (1.0, 0.1, 0.1)}), "pools' r_int=nan out of range"),
])
def test_the_observations_step_refuses_bad_arguments_before_writing(tmp_path, kwargs, message):
    from experiments import observations as obs

    options = dict(runs=2, points=(1.0,), fields=FIELDS, pools=POOLS, policies=tmp_path)
    with pytest.raises(ValueError, match=message):
        obs.observations(tmp_path, **{**options, **kwargs})
    assert not (tmp_path / "observations.csv").exists()
