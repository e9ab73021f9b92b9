"""The more-observations step: its rows against independent evaluations."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from baselines import FeedbackSwitching, RegimeSwitching
from sacrifice_env import make_config
from sacrifice_env.analytic import analytic_optimum
from sacrifice_env.evaluate import evaluate

FIELDS = {"T": 100.0, "observe_corrective": True, "tau_memory": 50.0}
POOLS = {1.0: (1.0, 0.005, 0.015), 3.0: (0.1, 0.01, 0.08)}
GENERALIST = "mappo_meanfield_general_seed1.pt"
GENERALIST_OBS = "mappo_meanfield_general_obs_seed0.pt"
GENERALIST_GOSSIP = "mappo_meanfield_general_gossip_seed2.pt"


def test_the_observations_step_rows_are_the_policies_own_runs(tmp_path):
    from conftest import committed_policies

    from experiments import observations as obs
    from experiments.learned import EVAL_SEED
    from experiments.learned import read as read_table
    from train.policy import LearnedPolicy

    policies = committed_policies(tmp_path / "policies", GENERALIST, GENERALIST_OBS,
                                  GENERALIST_GOSSIP)
    results = Path(__file__).resolve().parents[1] / "results"
    for preset in ("meanfield", "paper_abm"):  # the adaptive rule's rows, for the figure
        shutil.copy(results / f"learned_{preset}.csv", tmp_path)
    rows = obs.observations(tmp_path, runs=4, points=(0.5, 3.0), fields=FIELDS, pools=POOLS,
                            heldup_runs=3, abm_points=(10.0,), abm_runs=2)
    kinds = (("regime", 7), ("generalist", 7), ("generalist_obs", 7), ("generalist_gossip", 7),
             ("regime_gossip", 7), ("generalist_gossip", 101))
    assert [(r["preset"], r["policy"], r["r_int"], r["seed"]) for r in rows] == [
        (preset, p, r, seed) for preset, r in (("meanfield", 0.5), ("meanfield", 3.0),
                                               ("paper_abm", 10.0))
        for p, seed in kinds]
    rule = RegimeSwitching({r: FeedbackSwitching(*p) for r, p in POOLS.items()}, obs.CROSSOVER)
    for r in rows:
        cfg = make_config(r["preset"], r_int=r["r_int"], **FIELDS)
        runs = 4 if r["preset"] == "meanfield" else 2
        if r["policy"] == "regime":
            alone = evaluate(rule, cfg, runs, seed=EVAL_SEED)
        elif r["policy"] == "regime_gossip":
            alone = evaluate(rule, cfg.replace(memory_gossip=True), runs, seed=EVAL_SEED)
        elif r["policy"] == "generalist":
            # it reads the paper's columns, and the options change no dynamics: its runs
            # are those of the paper's config
            plain = make_config(r["preset"], r_int=r["r_int"], T=FIELDS["T"])
            alone = evaluate(LearnedPolicy(policies / GENERALIST), plain, runs, seed=EVAL_SEED)
            assert r["training_seed"] == "1"
        elif r["policy"] == "generalist_gossip":  # on the config it was trained on
            alone = evaluate(LearnedPolicy(policies / GENERALIST_GOSSIP),
                             cfg.replace(memory_gossip=True), r["runs"], seed=r["seed"])
            assert r["training_seed"] == "2"
            assert r["runs"] == {("meanfield", 7): 4, ("meanfield", 101): 3,
                                 ("paper_abm", 7): 2, ("paper_abm", 101): 2}[
                                     (r["preset"], r["seed"])]
        else:
            alone = evaluate(LearnedPolicy(policies / GENERALIST_OBS), cfg, runs, seed=EVAL_SEED)
            assert r["training_seed"] == "0"
        assert r["steady_mean"] == pytest.approx(alone.steady.mean(), rel=1e-12)
        assert r["pl"] == pytest.approx(alone.steady_occupancy[3] * cfg.N, rel=1e-12)
        # the mean-field optimum of the row's own preset (N, r_L, tau_p)
        optimum = analytic_optimum(cfg.N, cfg.r_L, r["r_int"], cfg.tau_p).productivity
        assert r["optimum"] == pytest.approx(optimum, rel=1e-12)
        assert r["over_optimum"] == pytest.approx(r["steady_mean"] / r["optimum"])
        assert r["pl"] + r["pl_dagger"] + r["lost_dr"] <= cfg.N + 1e-9
    # one seed a policy: the pooled ratio is that seed's
    table = obs.pooled(rows)
    assert table[("regime", 0.5)][0] == pytest.approx(rows[0]["over_optimum"])
    section = "\n".join(obs.readme_section(tmp_path))
    assert f"| regime | {rows[0]['over_optimum']:.3f} ± " in section
    assert "| generalist_obs |" in section and "| regime_gossip |" in section
    assert "| generalist_gossip |" in section
    held = obs.pooled(rows, 101)
    assert held[("generalist_gossip", 3.0)][0] == pytest.approx(rows[11]["over_optimum"])
    assert ("| generalist_gossip, held up (seed 101, 3 runs a training seed) | "
            f"{rows[5]['over_optimum']:.3f} ± ") in section
    # paper_abm: its own table, the meanfield one without its rows
    assert obs.pooled(rows, 7, "paper_abm")[("regime", 10.0)][0] == pytest.approx(
        rows[12]["over_optimum"])
    assert ("regime", 10.0) not in table
    abm = section[section.index("The same rules and policies at the `paper_abm` points"):]
    assert "| policy | 10 | worst |" in abm
    assert f"| regime | {rows[12]['over_optimum']:.3f} ± " in abm
    assert ("| generalist_gossip, held up (seed 101, 2 runs a training seed) | "
            f"{rows[17]['over_optimum']:.3f} ± ") in abm
    assert "tau_p is 10 s against 100 s" in abm
    adaptive = read_table(tmp_path, "paper_abm")[(10.0, "adaptive")]
    ratio = float(adaptive["sim_steady_mean"]) / float(adaptive["optimum"])
    assert f"| adaptive (learned tables) | {ratio:.3f} ± " in abm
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
    (dict(abm_runs=0), "abm_runs=0 out of range"),
    (dict(abm_points=(-2.0,)), "r_int=-2.0 out of range"),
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


def test_the_gossip_generalists_targets_count_its_points_on_both_sets_of_runs(tmp_path):
    """The scorecard's sentence on generalist_gossip, from hand-made rows: one point above
    0.90 and one below on the step's runs, both above on the held-up runs; on paper_abm one
    point above the adaptive rule and one below; the adaptive rule's means are the
    committed learned tables'."""
    from experiments import observations as obs
    from experiments.learned import read as read_table
    from sacrifice_env.outputs import csv_text

    assert obs.gossip_targets(tmp_path) == ""  # nothing to read
    results = Path(__file__).resolve().parents[1] / "results"
    shutil.copy(results / "learned_meanfield.csv", tmp_path)
    table = read_table(tmp_path, "meanfield")
    ratios = {(7, 0.5): 0.95, (7, 3.0): 0.85, (101, 0.5): 0.96, (101, 3.0): 0.97}
    rows = []
    for (seed, r_int), ratio in ratios.items():
        optimum = float(table[(r_int, "adaptive")]["optimum"])
        rows.append({"preset": "meanfield", "policy": "generalist_gossip", "training_seed": "0",
                     "seed": seed, "r_int": r_int, "optimum": optimum,
                     "steady_mean": ratio * optimum, "steady_ci95": 0.001, "runs": 4})
    (tmp_path / "observations.csv").write_text(csv_text(rows, "hand-made"))
    above = {seed: sum(ratios[(seed, r)] * float(table[(r, "adaptive")]["optimum"])
                       > float(table[(r, "adaptive")]["sim_steady_mean"]) for r in (0.5, 3.0))
             for seed in (7, 101)}
    text = obs.gossip_targets(tmp_path)
    assert ("on this step's runs, at 0.90 of the optimum or more at 1 of 2 points (worst "
            f"0.850, r_int 3) and above the simulated adaptive rule at {above[7]} of 2") in text
    assert ("on the held-up runs, at 0.90 of the optimum or more at 2 of 2 points (worst "
            f"0.960, r_int 0.5) and above the simulated adaptive rule at {above[101]} of 2") in text

    assert "paper_abm" not in text  # no paper_abm rows

    # paper_abm: 1.02 and 0.5 times the adaptive rule at r_int 3 and 10, on both seeds
    shutil.copy(results / "learned_paper_abm.csv", tmp_path)
    abm = read_table(tmp_path, "paper_abm")
    for seed in (7, 101):
        for r_int, times in ((3.0, 1.02), (10.0, 0.5)):
            row = abm[(r_int, "adaptive")]
            rows.append({"preset": "paper_abm", "policy": "generalist_gossip",
                         "training_seed": "0", "seed": seed, "r_int": r_int,
                         "optimum": float(row["optimum"]),
                         "steady_mean": times * float(row["sim_steady_mean"]),
                         "steady_ci95": 0.001, "runs": 2})
    (tmp_path / "observations.csv").write_text(csv_text(rows, "hand-made"))
    text = obs.gossip_targets(tmp_path)
    assert ("on the held-up runs, at 0.90 of the optimum or more at 2 of 2 points") in text
    assert ("On `paper_abm`, where it was not trained, above the simulated adaptive rule at 1 "
            "of 2 points on this step's runs (worst / adaptive 0.500, r_int 10) and at 1 of 2 "
            "points on the held-up runs (worst / adaptive 0.500, r_int 10).") in text
