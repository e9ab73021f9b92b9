"""The task suite and ``sacrifice benchmark`` (issue #14): the tasks' protocols and
references, the cache of references, the normalised score and the command line."""

from __future__ import annotations

import json
import math

import pytest

from baselines import IndividualSwitching, OptimalFixed
from experiments import benchmark
from experiments.cli import main
from sacrifice_env import analytic, make_config
from sacrifice_env.evaluate import predict
from sacrifice_env.outputs import csv_text, read_csv
from sacrifice_env.tasks import TASKS, Task, task

TINY = (
    Task("tiny.meanfield", "paper", "meanfield", dict(N=6, T=40.0, r_int=1.0), runs=3),
    Task("tiny.regimes", "regimes", "meanfield",
         dict(N=6, T=40.0, r_int_schedule=((0, 0.3), (20.0, 10.0))), metric="episode", runs=3),
)


def test_every_task_has_a_valid_config_and_its_own_seed():
    assert len(TASKS) == len({t.name for t in TASKS.values()})
    for t in TASKS.values():
        cfg = t.config
        assert cfg.initial_state == "paper" and cfg.r_int_range is None
        # never the results' evaluation seed (7) or the searches' (1000, 1001)
        assert t.seed not in (7, 1000, 1001) and t.runs >= 32
    assert {t.scenario for t in TASKS.values()} >= {"paper", "regimes", "noisy_fixes", "estimated",
                                                    "failures", "heterogeneous"}


def test_task_references_follow_the_closed_forms_where_they_hold():
    mf = task("paper.meanfield_r1").optimum()
    assert mf.exact and mf.value == pytest.approx(
        float(analytic.analytic_optimum(30, 0.04, 1.0, 100.0).productivity))
    noisy = task("noisy_fixes.meanfield").optimum()
    q = float(analytic.fix_success_probability(0.5, 0.4))
    assert noisy.exact and noisy.value == pytest.approx(
        float(analytic.analytic_optimum(30, 0.04, q * 3.0, 100.0).productivity))
    assert noisy.value < task("paper.meanfield_r3").optimum().value
    regimes = task("regimes.meanfield").optimum()
    low, high = (float(analytic.analytic_optimum(30, 0.04, r, 100.0).productivity)
                 for r in (0.3, 10.0))
    assert not regimes.exact and regimes.value == pytest.approx((low + high) / 2)
    estimated = task("estimated.meanfield").optimum()
    assert not estimated.exact and estimated.value == pytest.approx(mf.value)
    # mixed robots: the better of the two closed forms that hold for them, which
    # optimal_fixed (PLs among the poor navigators) reaches here
    mixed = task("heterogeneous.meanfield")
    cfg = mixed.config
    fixed = analytic.heterogeneous_fixed_optimum(cfg.r_L_per_agent, cfg.r_int)[0]
    alone = analytic.heterogeneous_individual_productivity(cfg.r_L_per_agent, cfg.tau_p_per_agent)
    assert mixed.optimum().exact and mixed.optimum().value == max(fixed, alone) == fixed
    assert fixed == pytest.approx(predict(OptimalFixed(), cfg))
    # the mix of navigators beats the homogeneous swarm's optimum with fixed PLs
    assert fixed > task("paper.meanfield_r3").optimum().value
    for name in ("paper.abm_r10", "paper.cylinder10", "regimes.abm", "noisy_fixes.abm",
                 "estimated.abm", "failures.meanfield", "failures.abm_pls", "heterogeneous.abm"):
        assert task(name).optimum() is None  # the mean-field model does not describe them


def test_a_bad_task_is_refused_when_defined():
    with pytest.raises(ValueError, match="metric='best' unknown"):
        Task("x", "paper", "meanfield", metric="best")
    with pytest.raises(ValueError, match="fix_noise=-1"):
        Task("x", "noisy_fixes", "meanfield", dict(fix_noise=-1))
    with pytest.raises(ValueError, match="task 'nope' unknown; valid tasks"):
        task("nope")


@pytest.fixture
def tiny_references(tmp_path):
    path = tmp_path / "refs.csv"
    refs = benchmark.references(TINY, path, quick=True, workers=1, progress=False)
    return path, refs


def test_references_cover_every_baseline_and_are_kept(tiny_references, monkeypatch):
    path, refs = tiny_references
    assert set(refs) == {t.name for t in TINY}
    for rows in refs.values():
        assert set(rows) == set(benchmark.REFERENCE_POLICIES)
        for r in rows.values():
            assert 0.0 <= float(r["score"]) <= 1.0 and int(r["runs"]) == 2
    assert read_csv(path)[0]["fingerprint"] == benchmark.fingerprint(TINY[0])

    # a second call reads them back: nothing is computed
    def fail(*args, **kwargs):
        raise AssertionError("computed again")

    monkeypatch.setattr(benchmark, "task_references", fail)
    assert benchmark.references(TINY, path, quick=True, workers=1, progress=False) == refs
    # a quick reference does not stand in for a full one
    rows = refs[TINY[0].name]
    assert benchmark._complete(rows, TINY[0], quick=True)
    assert not benchmark._complete(rows, TINY[0], quick=False)


def test_a_changed_protocol_computes_its_references_again(tiny_references):
    path, refs = tiny_references
    changed = Task("tiny.meanfield", "paper", "meanfield", dict(N=6, T=40.0, r_int=1.0), runs=4)
    assert benchmark.fingerprint(changed) != benchmark.fingerprint(TINY[0])
    again = benchmark.references([changed], path, quick=True, workers=1, progress=False)
    assert again["tiny.meanfield"]["adaptive"]["fingerprint"] == benchmark.fingerprint(changed)
    # the other task's rows are still in the file
    assert {r["task"] for r in read_csv(path)} == {t.name for t in TINY}


def test_the_adaptive_rule_scores_0_and_the_best_reference_1(tiny_references):
    _, refs = tiny_references
    for t in TINY:
        rows = {p: benchmark.reference_rows([t], refs, p)[0] for p in benchmark.REFERENCE_POLICIES}
        assert rows["adaptive"]["normalised"] == 0.0
        best = rows["adaptive"]["best_reference"]
        if best != "optimum":
            assert rows[best]["normalised"] == pytest.approx(1.0)
        assert all(r["normalised"] <= 1.0 + 1e-12 for r in rows.values())


def test_scoring_a_policy_repeats_its_reference_exactly(tiny_references):
    # the same policy, runs and seed: the benchmark's score equals the reference's
    _, refs = tiny_references
    quick = [Task(t.name, t.scenario, t.preset, t.fields, t.metric, runs=2) for t in TINY]
    rows = benchmark.score_policy("individual", [IndividualSwitching()], quick, refs,
                                  progress=False)
    for row, t in zip(rows, TINY):
        assert row["score"] == pytest.approx(float(refs[t.name]["individual"]["score"]), abs=1e-12)
        assert row["runs"] == 2 and row["note"] == ""


def test_a_policy_for_another_robot_count_is_not_applicable(tiny_references):
    _, refs = tiny_references

    class ThirtyRobots(IndividualSwitching):
        def reset(self, cfg, B, generator=None):
            if cfg.N != 30:
                raise ValueError(f"this policy was trained for N=30 robots, the config has N={cfg.N}")
            super().reset(cfg, B, generator)

    rows = benchmark.score_policy("thirty", [ThirtyRobots()], TINY, refs, progress=False)
    assert all(math.isnan(r["score"]) and r["note"].startswith("not applicable") for r in rows)


def test_benchmark_lists_its_tasks(capsys):
    assert main(["benchmark", "--list"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in TASKS)


@pytest.mark.parametrize("argv, match", [
    (["--policy", "nope"], "--policy 'nope' unknown"),
    (["--policy", "adaptive", "a.pt"], "not both"),
    (["--tasks", "nope"], "task 'nope' unknown"),
    (["--policy", "missing.pt"], "--policy missing.pt"),
])
def test_benchmark_refuses_bad_arguments(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["benchmark", *argv, "--references", "/nonexistent/refs.csv"])
    assert exc.value.code == 2
    assert match in capsys.readouterr().err


def test_benchmark_reads_its_references_and_normalises_against_the_optimum(tmp_path, capsys):
    t = task("paper.meanfield_r1")
    opt = t.optimum().value
    scores = dict(optimal_fixed=0.20, best_fixed_sim=0.21, individual=0.19, adaptive=0.15,
                  feedback=0.23)
    rows = [{"task": t.name, "policy": p, "score": s, "ci95": 0.01, "runs": 64,
             "parameters": "", "fingerprint": benchmark.fingerprint(t), "quick": False}
            for p, s in scores.items()]
    refs = tmp_path / "refs.csv"
    refs.write_text(csv_text(rows, "hand-made references"))
    out = tmp_path / "b.json"
    assert main(["benchmark", "--policy", "feedback", "--tasks", t.name, "--references",
                 str(refs), "--out", str(out)]) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["best_reference"] == "optimum" and row["optimum_exact"] is True
    assert row["normalised"] == pytest.approx((0.23 - 0.15) / (opt - 0.15))
    assert row["to_optimum"] == pytest.approx(0.23 / opt)
    assert "paper.meanfield_r1" in capsys.readouterr().out


def test_the_suite_leaves_the_paper_presets_as_they_are():
    for t in TASKS.values():
        if t.scenario == "paper":
            extra = set(t.fields) - {"r_int"}
            assert not extra, (t.name, extra)
            assert make_config(t.preset).fix_noise == 0.0


def test_the_results_table_and_figure_are_built_from_the_references(tmp_path, monkeypatch):
    monkeypatch.setattr(benchmark, "TASKS", {t.name: t for t in TINY})
    rows = benchmark.build(tmp_path, quick=True, workers=1)
    assert {(r["task"], r["policy"]) for r in rows} == {
        (t.name, p) for t in TINY for p in benchmark.REFERENCE_POLICIES}
    assert (tmp_path / "benchmark.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    first = (tmp_path / "benchmark.csv").read_text().splitlines()[0]
    assert first.startswith("# sacrifice reproduce --steps benchmark") and "commit" in first
    section = benchmark.readme_section(tmp_path)
    assert section[0].startswith("## Beyond the paper")
    table = [line for line in section if line.startswith("| `tiny.")]
    assert len(table) == 2 and "(0.00)" in table[0]  # the adaptive column's 0


def test_a_policy_trained_on_a_task_is_scored_on_that_task_only(tmp_path, monkeypatch):
    from train.mappo import parse_args, train

    monkeypatch.setattr(benchmark, "TASKS", {t.name: t for t in TINY})
    out = tmp_path / "run"
    train(parse_args(["--preset", "meanfield", "--set", "N=6", "--set", "T=40.0",
                      "--set", "r_int=1.0", "--num-envs", "2", "--total-iters", "1",
                      "--out", str(out)]))
    (tmp_path / "policies" / "tasks").mkdir(parents=True)
    target = tmp_path / "policies" / "tasks" / "mappo_task_tiny.meanfield_seed0.pt"
    target.write_bytes((out / "policy.pt").read_bytes())
    rows = benchmark.build(tmp_path, quick=True, workers=1)
    mine = [r for r in rows if r["policy"] == benchmark.TASK_TRAINED]
    assert [(r["task"], r["runs"]) for r in mine] == [("tiny.meanfield", 3)]
    assert "mappo_on_task = MAPPO trained on the task (seeds: tiny.meanfield 1)" in (
        tmp_path / "benchmark.csv").read_text().splitlines()[0]
    header = next(line for line in benchmark.readme_section(tmp_path) if line.startswith("| task"))
    assert header.endswith("| mappo_on_task |")


def test_who_sacrifices_counts_each_kind_of_robots_steps_as_pl(tmp_path):
    from baselines.feedback import FeedbackSwitching
    from experiments.learned import feedback_from, feedback_parameters

    mixed = Task("tiny.mixed", "heterogeneous", "meanfield",
                 dict(N=6, T=40.0, r_int=3.0, r_L_factor=(0.25, 4.0) * 3), runs=3)
    pls = OptimalFixed().initial_pl(mixed.config)
    rule = FeedbackSwitching(2.0, 0.05, 0.5)
    assert feedback_parameters(feedback_from(feedback_parameters(rule))) == \
        feedback_parameters(rule)
    # a row of the search cache gives the same rule as its text
    row = {"switch_rate": "2.0", "dr_below": "0.05", "pl_below": "0.5"}
    assert feedback_parameters(feedback_from(row)) == feedback_parameters(rule)
    rows = benchmark.who_sacrifices(mixed, {"optimal_fixed": [OptimalFixed()], "feedback": [rule]})
    share = {(r["policy"], r["r_L_factor"]): r for r in rows}
    # fixed PLs: exactly the chosen poor navigators are PLs at every step
    assert share["optimal_fixed", 4.0]["pl"] == pytest.approx(len(pls) / 3)
    assert share["optimal_fixed", 0.25]["pl"] == 0.0 and share["optimal_fixed", 4.0]["robots"] == 3
    assert all(0 <= r["pl"] + r["pl_dagger"] + r["lost"] <= 1 for r in rows)
    (tmp_path / "benchmark_who_sacrifices.csv").write_text(csv_text(rows, "test"))
    section = benchmark._who_sacrifices_section(tmp_path)
    assert "| policy | r_L × 0.25 | r_L × 4 |" in section
    assert f"| optimal_fixed | 0.000 / 0.000 | {len(pls) / 3:.3f} / 0.000 |" in section


def test_the_verdict_says_where_the_generalist_beats_the_hand_rules():
    rows = [{"task": t.name, "policy": "generalist", "score": "0.3", "normalised": v}
            for t, v in zip(TINY, ("1.2", "-0.3"))]
    text = benchmark._verdict(rows, TINY)[1]
    assert "2 of 2 tasks" in text
    assert "above the best reference on 1 (`tiny.meanfield`)" in text
    assert "between the adaptive rule and the best reference on 0;" in text
    assert "at or below the adaptive rule on 1 (`tiny.regimes`)" in text
    assert benchmark._verdict([], TINY) == []


def test_the_committed_references_are_the_current_tasks_own():
    # a config field added later, at its default in every task, must leave the references
    # valid: otherwise every rebuild computes all of them again for the same scores
    rows = read_csv(benchmark.REFERENCES)
    stored = {r["task"]: r["fingerprint"] for r in rows}
    assert stored == {t.name: benchmark.fingerprint(t) for t in TASKS.values()}
