"""The held-up check: the learned tables' rows evaluated again on another seed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import committed_policies

from sacrifice_env import make_config
from sacrifice_env.evaluate import evaluate
from sacrifice_env.outputs import csv_text

FIELDS = {"T": 20.0}
POINT = ("meanfield", 0.3)
NAMES = ("mappo_meanfield_rint0.3_seed0.pt", "mappo_meanfield_rint0.3_seed1.pt")


def _table(out, policies, runs: int, monkeypatch) -> None:
    """A learned_meanfield.csv holding the MAPPO row at r_int 0.3, made the tables' way on
    the shortened config."""
    from experiments import learned

    cfg = make_config("meanfield", r_int=0.3, **FIELDS)
    base = {"preset": "meanfield", "r_int": 0.3, "optimum": 0.2, "optimum_strategy": "individual"}
    with monkeypatch.context() as patch:
        patch.setitem(learned.EVAL_RUNS, "meanfield", runs)
        rows = [row for name in ("mappo", learned.EVENTS)
                for row in learned._learned(name, sorted(policies.glob("mappo_*.pt")), cfg,
                                            base, "")]
    (out / "learned_meanfield.csv").write_text(csv_text(rows, "a test table"))


def test_the_same_seed_holds_up_exactly_and_another_differs_by_its_standard_error(
        tmp_path, monkeypatch):
    from experiments import heldup
    from experiments.learned import EVAL_SEED
    from train.policy import LearnedPolicy

    policies = committed_policies(tmp_path / "policies", *NAMES)
    _table(tmp_path, policies, 6, monkeypatch)
    # evaluated on the tables' own seed, every number is the table's, for the actors on
    # their grid and for them deciding at their robots' events too
    rows = heldup.heldup(tmp_path, policies, runs=6, fields=FIELDS, points=(POINT,),
                         seed=EVAL_SEED)
    assert [row["policy"] for row in rows] == ["mappo", "mappo_events"]
    for row in rows:
        assert row["training_seeds"] == "0 1"
        assert row["heldup_runs"] == row["table_runs"] == 12
        assert row["difference"] == 0.0 and row["z"] == 0.0
        assert row["heldup_to_optimum"] == row["table_to_optimum"] == pytest.approx(
            row["table_mean"] / 0.2)
    # on another seed: other runs, and z is the difference over sqrt(se1^2 + se2^2), the
    # standard errors sd / sqrt(n) of the two pooled samples
    row, events = heldup.heldup(tmp_path, policies, runs=6, fields=FIELDS, points=(POINT,))
    cfg = make_config("meanfield", r_int=0.3, **FIELDS)
    at_events = np.concatenate([evaluate(LearnedPolicy(policies / n, events=True), cfg, 6,
                                         seed=heldup.HELDUP_SEED).steady for n in NAMES])
    assert events["heldup_mean"] == pytest.approx(at_events.mean(), rel=1e-12)
    samples = [np.concatenate([evaluate(LearnedPolicy(policies / n), cfg, 6, seed=s).steady
                               for n in NAMES]) for s in (EVAL_SEED, heldup.HELDUP_SEED)]
    assert row["table_mean"] == pytest.approx(samples[0].mean(), rel=1e-12)
    assert row["heldup_mean"] == pytest.approx(samples[1].mean(), rel=1e-12)
    se = [np.std(x, ddof=1) / math.sqrt(len(x)) for x in samples]
    assert row["difference"] != 0.0
    assert row["z"] == pytest.approx(row["difference"] / math.hypot(*se), rel=1e-9)
    section = "\n".join(heldup.readme_section(tmp_path))
    assert "| meanfield | 0.3 | mappo |" in section
    assert "12 on `meanfield`" not in section and "6 on `meanfield`" in section  # per seed
    assert "Over the 2 rows" in section


def test_the_held_up_check_needs_the_tables_and_says_so_before_evaluating(tmp_path):
    from experiments import heldup

    policies = committed_policies(tmp_path / "policies", NAMES[0])
    with pytest.raises(FileNotFoundError, match="run the step 'learned' first"):
        heldup.heldup(tmp_path, policies, runs=2, fields=FIELDS, points=(POINT,))
    assert not (tmp_path / "heldup.csv").exists()
    # a table without the policy's row: rebuild it, not a silent gap
    (tmp_path / "learned_meanfield.csv").write_text(csv_text(
        [{"preset": "meanfield", "r_int": 0.3, "strategy": "individual",
          "sim_steady_mean": 0.2, "sim_steady_ci95": 0.01, "runs": 4}], "a test table"))
    with pytest.raises(ValueError, match="no row 'mappo' at r_int=0.3"):
        heldup.heldup(tmp_path, policies, runs=2, fields=FIELDS, points=(POINT,))
    assert not (tmp_path / "heldup.csv").exists()


def test_the_held_up_points_are_every_point_of_the_learned_tables():
    from experiments.heldup import HELDUP_SEED, sweep_points
    from experiments.learned import EVAL_SEED
    from train.sweep import R_INT

    assert sweep_points() == tuple((p, r) for p in ("meanfield", "paper_abm") for r in R_INT[p])
    assert HELDUP_SEED != EVAL_SEED
