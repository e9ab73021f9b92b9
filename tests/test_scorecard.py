"""The scorecard of results/README.md: each target checked on hand-built tables whose
verdicts are known by construction."""

import pytest

from experiments import scorecard
from experiments.learned import BASELINE_ROWS
from sacrifice_env.outputs import csv_text, write_atomic

# (r_int, optimum): baselines as (mean, ci95), learned as seed means
MEANFIELD = {
    0.5: (0.2, {"individual": (0.200, 0.002), "adaptive": (0.190, 0.002),
                "optimal_fixed": (0.15, 0.001)},
          {"mappo": [0.1985], "mappo_events": [0.199], "ippo": [0.185], "generalist": [0.181]}),
    3.0: (0.4, {"optimal_fixed": (0.430, 0.001), "adaptive": (0.200, 0.002),
                "individual": (0.2, 0.002)},
          {"mappo": [0.37, 0.39], "mappo_events": [0.42, 0.43], "ippo": [0.35],
           "generalist": [0.39]}),
}
PAPER_ABM = {
    10.0: (0.29, {"best_fixed_sim": (0.300, 0.002), "adaptive": (0.25, 0.001)},
           {"mappo": [0.301], "ippo": [0.30, 0.10, 0.31], "generalist": [0.24]}),
}


def table_rows(points: dict, preset: str) -> list[dict]:
    rows = []
    for r, (optimum, baselines, learned) in points.items():
        for name, (mean, ci) in baselines.items():
            assert name in BASELINE_ROWS
            rows.append({"preset": preset, "r_int": r, "optimum": optimum, "strategy": name,
                         "sim_steady_mean": mean, "sim_steady_ci95": ci, "seed_means": f"{mean}"})
        for name, seeds in learned.items():
            rows.append({"preset": preset, "r_int": r, "optimum": optimum, "strategy": name,
                         "sim_steady_mean": sum(seeds) / len(seeds), "sim_steady_ci95": 0.001,
                         "seed_means": " ".join(map(str, seeds))})
    return rows


def as_table(rows: list[dict]) -> dict:
    # what experiments.learned.read gives: CSV strings keyed by (r_int, strategy)
    return {(float(r["r_int"]), r["strategy"]): {k: str(v) for k, v in r.items()} for r in rows}


@pytest.fixture
def tables():
    return {"meanfield": as_table(table_rows(MEANFIELD, "meanfield")),
            "paper_abm": as_table(table_rows(PAPER_ABM, "paper_abm"))}


def find(results, *words):
    """The check of the one target whose text has every word of ``words``; the targets of
    the actors deciding at events too only where "events" is one of them."""
    (check,) = [c for target, c in results if all(w in target.text for w in words)
                and ("events" in target.text) == ("events" in words)]
    return check


def test_each_target_counts_the_points_that_pass_and_names_the_worst(tables):
    results = scorecard.checks(tables)
    mappo = find(results, "meanfield", "MAPPO", "0.95")
    assert (mappo.passed, mappo.points, mappo.worst_r_int) == (2, 2, 3.0)
    assert mappo.worst == pytest.approx(0.95) and mappo.met
    aim = find(results, "meanfield", "MAPPO", "0.98")
    assert (aim.passed, aim.met) == (1, False)
    # 0.1985 is inside [0.198, 0.202]; 0.38 is 0.049 below 0.429, 0.1225 of the optimum
    within = find(results, "meanfield", "MAPPO", "interval")
    assert (within.passed, within.worst_r_int) == (1, 3.0)
    assert within.worst == pytest.approx(0.049 / 0.4)
    assert find(results, "paper_abm", "MAPPO", "interval").met
    ippo = find(results, "meanfield", "IPPO")
    assert (ippo.passed, ippo.worst_r_int) == (1, 3.0) and ippo.worst == pytest.approx(0.875)
    generalist = find(results, "meanfield", "generalist", "0.90")
    assert generalist.met and generalist.worst == pytest.approx(0.905)
    above = find(results, "meanfield", "generalist", "adaptive")
    assert (above.passed, above.worst_r_int) == (1, 0.5)
    assert above.worst == pytest.approx(0.181 / 0.190)
    assert not find(results, "paper_abm", "generalist", "adaptive").met
    # the same actors deciding at events too, a row of their own: 0.995 and 1.0625 of the
    # optimum; 0.199 inside [0.198, 0.202], 0.425 0.004 below 0.429, 0.01 of the optimum
    aim = find(results, "meanfield", "events", "0.98")
    assert aim.met and aim.worst == pytest.approx(0.995) and aim.worst_r_int == 0.5
    within = find(results, "meanfield", "events", "interval")
    assert (within.passed, within.worst_r_int) == (1, 3.0)
    assert within.worst == pytest.approx(0.004 / 0.4)


def test_a_collapse_is_one_training_seed_below_half_the_best_baseline(tables):
    # the pooled mean (0.237) is not what counts: seed 1 reached a third of 0.30
    collapse = find(scorecard.checks(tables), "paper_abm", "IPPO")
    assert collapse.worst == pytest.approx(0.10 / 0.30) and not collapse.met
    PAPER_ABM_FIXED = {10.0: (*PAPER_ABM[10.0][:2], {**PAPER_ABM[10.0][2],
                                                      "ippo": [0.30, 0.16, 0.31]})}
    tables["paper_abm"] = as_table(table_rows(PAPER_ABM_FIXED, "paper_abm"))
    assert find(scorecard.checks(tables), "paper_abm", "IPPO").met


def test_the_held_up_rows_are_checked_against_the_tables_baselines(tables):
    heldup = [{"preset": "meanfield", "r_int": "0.5", "policy": "mappo", "heldup_mean": "0.1975",
               "heldup_seed_means": "0.1975"},
              {"preset": "meanfield", "r_int": "3.0", "policy": "mappo", "heldup_mean": "0.4295",
               "heldup_seed_means": "0.4295"}]
    results = scorecard.checks(tables, heldup)
    within = find(results, "meanfield", "MAPPO", "interval")
    # 0.1975 is now below 0.198, 0.4295 inside 0.429-0.431
    assert (within.passed, within.worst_r_int) == (1, 0.5)
    assert within.worst == pytest.approx(0.0005 / 0.2)
    # no held-up IPPO rows: that target has nothing to check there
    assert find(results, "meanfield", "IPPO") is None


def test_the_readme_says_met_only_where_the_tables_and_the_held_up_runs_both_pass(tmp_path):
    for preset, points in (("meanfield", MEANFIELD), ("paper_abm", PAPER_ABM)):
        write_atomic(tmp_path / f"learned_{preset}.csv", csv_text(table_rows(points, preset), "test"))
    lines = scorecard.readme_section(tmp_path)
    rows = {line.split(" | ")[0].lstrip("| "): line for line in lines if line.startswith("| `")}
    assert len(rows) == len(scorecard.TARGETS)
    paper_mappo = next(v for k, v in rows.items() if k.startswith("`paper_abm` MAPPO"))
    assert paper_mappo.endswith("| yes |")  # no heldup.csv: the tables alone decide
    heldup = [{"preset": "paper_abm", "r_int": 10.0, "policy": "mappo", "heldup_mean": 0.290,
               "heldup_seed_means": "0.290"}]
    write_atomic(tmp_path / "heldup.csv", csv_text(heldup, "test"))
    rows = {line.split(" | ")[0].lstrip("| "): line
            for line in scorecard.readme_section(tmp_path) if line.startswith("| `")}
    paper_mappo = next(v for k, v in rows.items() if k.startswith("`paper_abm` MAPPO"))
    assert "largest shortfall / optimum 0.028 (r_int 10)" in paper_mappo  # (0.298 - 0.290) / 0.29
    assert paper_mappo.endswith("| no |")
