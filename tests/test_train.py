"""MAPPO/IPPO training: a short smoke run, exact resume, and the trained policy as a policy."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines import Policy
from sacrifice_env import OBS_FIELDS, make_config
from sacrifice_env.evaluate import evaluate
from sacrifice_env.outputs import read_csv
from train import files
from train.mappo import TIMING_KEYS
from train.mappo import main as train_main
from train.mappo import parse_args, train
from train.policy import LearnedPolicy

# An easy setting: 6 robots for 4 s of paper_abm (tau_L = 3.46 s). Switching at random
# throws the swarm into PL_dagger; keeping every DR a DR is worth about 0.87.
EASY = ["--preset", "paper_abm", "--set", "T=4.0", "--set", "N=6", "--num-envs", "8",
        "--lr", "3e-3", "--minibatch", "400"]


class UniformRandom(Policy):
    name = "random"

    def reset(self, cfg, B, generator=None):
        self._generator = generator

    def act(self, obs):
        return torch.rand(obs.shape[:2], generator=self._generator) < 0.5


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    rows = train(parse_args(EASY + ["--total-iters", "15", "--out", str(out)]))
    return out, rows


def test_smoke_training_lowers_the_loss_and_beats_a_random_policy(trained):
    out, rows = trained
    assert len(rows) == 15
    # every update phase lowers the PPO loss on the batch it trained on
    lowered = [r["loss_after"] < r["loss_before"] for r in rows]
    assert sum(lowered) >= 13, lowered
    assert rows[-1]["productivity"] > rows[0]["productivity"] + 0.3
    cfg = make_config("paper_abm", T=4.0, N=6)
    learned = evaluate(LearnedPolicy(out / "policy.pt"), cfg, 32, seed=1).episode_summary
    random = evaluate(UniformRandom(), cfg, 32, seed=1).episode_summary
    assert learned.mean > random.mean + 0.3, (learned, random)
    assert (out / "log.csv").read_text().count("\n") == 16  # header + one row an iteration


def test_resume_gives_the_same_numbers_as_an_uninterrupted_run(tmp_path):
    # periodic evaluation on: it must draw nothing from the training's generators
    args = EASY + ["--set", "T=1.0", "--checkpoint-every", "2", "--eval-every", "1",
                   "--eval-runs", "2"]
    whole = train(parse_args(args + ["--total-iters", "4", "--out", str(tmp_path / "a")]))
    train(parse_args(args + ["--total-iters", "2", "--out", str(tmp_path / "b")]))
    resumed = train(parse_args(args + ["--total-iters", "4", "--out", str(tmp_path / "b"),
                                       "--resume"]))
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in rows]  # noqa: E731
    assert strip(resumed) == strip(whole)
    a = torch.load(tmp_path / "a" / "policy.pt", weights_only=True)["actor"]
    b = torch.load(tmp_path / "b" / "policy.pt", weights_only=True)["actor"]
    a, b = files.tensors(a), files.tensors(b)  # tensordict 0.11 adds metadata entries
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_ippo_runs_names_itself_and_logs_to_tensorboard(tmp_path):
    train(parse_args(EASY + ["--set", "T=0.5", "--no-mappo", "--total-iters", "1",
                             "--tensorboard", "--out", str(tmp_path)]))
    assert LearnedPolicy(tmp_path / "policy.pt").name == "ippo"
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))


def test_periodic_evaluation_logs_the_policy_and_its_references(tmp_path):
    rows = train(parse_args(EASY + ["--set", "T=0.5", "--total-iters", "3", "--eval-every", "2",
                                    "--eval-runs", "3", "--out", str(tmp_path)]))
    assert ["eval_steady" in r for r in rows] == [False, True, True]  # every 2nd and the last
    assert 0 <= rows[1]["eval_steady"] <= 1 and rows[1]["eval_ci95"] >= 0
    cfg = make_config("paper_abm", T=0.5, N=6)
    from sacrifice_env.analytic import analytic_optimum

    assert rows[1]["optimum"] == float(analytic_optimum(6, cfg.r_L, cfg.r_int, cfg.tau_p).productivity)
    header = (tmp_path / "log.csv").read_text().splitlines()[0].split(",")
    assert {"eval_steady", "adaptive_steady", "collect_fps", "train_fps"} <= set(header)


def test_training_on_short_episodes_keeps_the_target_config(tmp_path):
    train(parse_args(EASY + ["--set", "T=2.0", "--train-T", "0.5", "--total-iters", "1",
                             "--out", str(tmp_path)]))
    saved = torch.load(tmp_path / "policy.pt", weights_only=True)
    assert saved["config"]["T"] == 2.0 and saved["args"]["train_T"] == 0.5


def test_the_actor_ignores_the_time_and_starts_out_rarely_switching(trained):
    out, _ = trained
    policy = LearnedPolicy(out / "policy.pt")
    obs = torch.rand(5, 6, len(OBS_FIELDS))
    later = obs.clone()
    later[..., OBS_FIELDS.index("time_fraction")] = 1 - later[..., OBS_FIELDS.index("time_fraction")]
    assert torch.equal(policy._net(obs), policy._net(later))
    from train.mappo import Args, build_modules

    actor, _ = build_modules(6, Args(switch_prior=0.02))
    probs = torch.softmax(actor.module[0].module(obs), -1)[..., 1]
    assert torch.allclose(probs, torch.full_like(probs, 0.02), rtol=0.5)  # near the prior


def test_learned_policy_samples_by_default_and_can_be_greedy(trained):
    out, _ = trained
    sampling, greedy = LearnedPolicy(out / "policy.pt"), LearnedPolicy(out / "policy.pt", greedy=True)
    cfg = make_config("paper_abm", T=4.0, N=6)
    obs = torch.rand(4000, 6, len(OBS_FIELDS))
    sampling.reset(cfg, 2)
    with pytest.raises(RuntimeError, match="generator"):
        sampling.act(obs)
    probs = torch.softmax(sampling._net(obs), -1)[..., 1]
    sampling.reset(cfg, 4000, torch.Generator().manual_seed(0))
    greedy.reset(cfg, 4000)
    drawn = sampling.act(obs).double().mean()
    # the sampled switch rate matches the actor's mean probability within 5 standard errors
    assert abs(drawn - probs.double().mean()) < 5 * (0.25 / probs.numel()) ** 0.5
    assert torch.equal(greedy.act(obs), probs > 0.5)


def test_sweep_point_trains_once_and_copies_its_policy_and_log(tmp_path):
    from train.sweep import run_name, train_point

    fast = ["--set", "T=5.0", "--train-T", "2.5", "--num-envs", "2", "--total-iters", "1",
            "--eval-runs", "2"]
    path = train_point("ippo", "meanfield", 0.3, 4, tmp_path / "pol", tmp_path / "work", fast)
    assert path == tmp_path / "pol" / f"{run_name('ippo', 'meanfield', 0.3, 4)}.pt"
    assert path.name == "ippo_meanfield_rint0.3_seed4.pt"
    assert LearnedPolicy(path).name == "ippo"
    assert path.with_suffix(".log.csv").read_text().count("\n") == 2
    stamp = path.stat().st_mtime_ns
    assert train_point("ippo", "meanfield", 0.3, 4, tmp_path / "pol", tmp_path / "work", fast) == path
    assert path.stat().st_mtime_ns == stamp  # already trained: skipped


def test_a_sweep_point_runs_on_the_threads_it_is_given(tmp_path):
    from train.sweep import run_name, sweep_point

    target = tmp_path / "pol" / f"{run_name('mappo', 'meanfield', 1.0, 0)}.pt"
    target.parent.mkdir()
    target.write_bytes(b"trained")  # a point already trained is found, not retrained
    target.with_name(target.name.removesuffix(".pt") + ".log.csv").write_text("iteration\n")
    before = torch.get_num_threads()
    try:
        for threads in (2, 1):
            files = sweep_point("mappo", "meanfield", 1.0, 0, str(tmp_path / "pol"),
                                str(tmp_path / "work"), (), "team", threads)
            assert torch.get_num_threads() == threads and files["policy"] == b"trained"
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("argv, message", [
    (["--threads", "0"], "--threads 0 out of range: must be >= 1"),
    (["--threads", "two"], "argument --threads: invalid int value: 'two'"),
    (["--threads", "2", "--ray", "local"], "--threads 2 with --ray"),
])
def test_the_sweep_refuses_bad_thread_counts(argv, message, capsys):
    from train.sweep import main as sweep_main

    with pytest.raises(SystemExit) as exc:
        sweep_main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_reward_scale_reaches_the_training_env(tmp_path):
    # the first iteration's rollout comes before any update, so it is the same with either
    # scale; at r_int = 0.3 on meanfield the optimum is 0.2 and the scaled rewards are 5x
    base = ["--preset", "meanfield", "--set", "r_int=0.3", "--set", "T=10.0", "--num-envs",
            "4", "--total-iters", "1", "--minibatch", "160"]
    plain = train(parse_args(base + ["--out", str(tmp_path / "a")]))[0]
    scaled = train(parse_args(base + ["--reward-scale", "optimum", "--out",
                                      str(tmp_path / "b")]))[0]
    assert plain["productivity"] > 0
    assert scaled["productivity"] == pytest.approx(5 * plain["productivity"], rel=1e-5)
    assert files.load(tmp_path / "b" / "policy.pt", "policy")["args"]["reward_scale"] == "optimum"


def test_the_sweep_builds_each_points_command_line_from_its_settings(tmp_path):
    from train.sweep import GENERAL, point_argv, settings

    argv = point_argv("ippo", "meanfield", 0.5, 2, tmp_path / "run", ["--total-iters", "3"])
    assert argv[:6] == ["--preset", "meanfield", "--seed", "2", "--out", str(tmp_path / "run")]
    assert argv[6:8] == ["--set", "r_int=0.5"]
    assert argv[8:] == [*settings("ippo", "meanfield", 0.5), "--total-iters", "3", "--no-mappo"]
    general = point_argv("mappo", "meanfield", GENERAL, 0, tmp_path / "g")
    assert general[6:] == settings("mappo", "meanfield", GENERAL)  # no r_int of a point
    assert parse_args(general).mappo
    # the generalist on the wider observations: the generalists' shared flags and the two
    # columns, in the config it trains and is evaluated on
    from train.args import Args
    from train.mappo import _configs
    from train.sweep import COMMON, GENERAL_OBS, GENERALIST_BASE, RECIPE, SHARED, run_name

    base = [*RECIPE["meanfield"], *SHARED, *COMMON, *GENERALIST_BASE["meanfield"]]
    assert general[6:6 + len(base)] == base
    wide = point_argv("mappo", "meanfield", GENERAL_OBS, 1, tmp_path / "o")
    assert wide[6:] == [*base, "--set", "observe_corrective=True",
                        "--set", "tau_memory=500.0", "--entropy", "0.01"]
    assert parse_args(wide).entropy == 10 * Args.entropy
    for cfg in _configs(parse_args(wide)):
        assert cfg.obs_fields[-2:] == ("rate_corrective", "rate_all_memory")
        assert cfg.tau_memory == 500.0
    assert run_name("mappo", "meanfield", GENERAL_OBS, 1) == "mappo_meanfield_general_obs_seed1"


def test_the_gossip_generalist_clones_the_rule_the_observations_step_simulates(tmp_path):
    """The third generalist trains with memory_gossip, from a clone of exactly the
    RegimeSwitching that experiments.observations builds from the committed tables'
    feedback rules, and is otherwise the wider observations' run with its own learning
    rate and bonus."""
    from experiments.observations import CROSSOVER, pool_rules
    from train.imitate import rule
    from train.mappo import _configs
    from train.sweep import GENERAL_GOSSIP, GENERAL_OBS, R_INT, point_argv, run_name

    gossip = parse_args(point_argv("mappo", "meanfield", GENERAL_GOSSIP, 1, tmp_path / "g"))
    wide = parse_args(point_argv("mappo", "meanfield", GENERAL_OBS, 1, tmp_path / "o"))
    assert gossip.set == [*wide.set, "memory_gossip=True"]
    assert gossip.train_set == wide.train_set == ["r_int_range=(0.01,100)"]
    assert (gossip.lr, gossip.entropy, gossip.imitate_epochs, gossip.critic_warmup,
            gossip.advantage_norm) == (1e-4, 0.001, 120, 5, "swarm")
    assert gossip.eval_r_int == list(R_INT["meanfield"])
    assert (gossip.select, gossip.select_by, gossip.select_runs) == ("best", "worst", 32)
    cloned = rule(ast.literal_eval(gossip.imitate))
    tables = pool_rules(str(Path(__file__).resolve().parents[1] / "results"
                            / "feedback_search.csv"))
    assert cloned.crossover == pytest.approx(CROSSOVER, rel=1e-15)
    assert {r: repr(p) for r, p in cloned.pools.items()} == {
        r: repr(p) for r, p in tables.items()}
    for cfg in _configs(gossip):
        assert cfg.memory_gossip and cfg.tau_memory == 500.0
    assert (run_name("mappo", "meanfield", GENERAL_GOSSIP, 2)
            == "mappo_meanfield_general_gossip_seed2")


def test_the_papers_generalist_clones_the_window_rule_and_goes_on_as_the_gossip_one(
        tmp_path):
    """The paper's generalist reads the paper's columns alone, starts from a clone of
    RegimeSwitching on them (the gossip generalist's pools, WINDOW_CROSSOVER) and goes on
    from it with the gossip generalist's settings, for 30 iterations."""
    from sacrifice_env import OBS_FIELDS
    from train.imitate import rule
    from train.mappo import _configs
    from train.sweep import (GENERAL, GENERAL_GOSSIP, IMITATED, WINDOW_CROSSOVER,
                             point_argv)

    paper = parse_args(point_argv("mappo", "meanfield", GENERAL, 0, tmp_path / "p"))
    gossip = parse_args(point_argv("mappo", "meanfield", GENERAL_GOSSIP, 0, tmp_path / "g"))
    assert paper.set == ["r_int=1.0"] and paper.train_set == ["r_int_range=(0.01,100)"]
    for cfg in _configs(paper):
        assert cfg.obs_fields == OBS_FIELDS
    cloned = rule(ast.literal_eval(paper.imitate))
    assert cloned.estimate == "window" and cloned.crossover == WINDOW_CROSSOVER
    assert {r: repr(p) for r, p in cloned.pools.items()} == {
        r: repr(p) for r, p in rule(IMITATED).pools.items()}
    same = ("lr", "entropy", "imitate_epochs", "critic_warmup", "advantage_norm", "eval_r_int",
            "eval_every", "select", "select_by", "select_runs")
    assert {k: getattr(paper, k) for k in same} == {k: getattr(gossip, k) for k in same}
    assert (paper.total_iters, gossip.total_iters) == (30, 60)


def test_per_point_mappo_above_the_crossover_starts_from_its_points_feedback_rule(tmp_path):
    """On meanfield, where a pool of PLs is the optimum, MAPPO's per-point run first clones
    the feedback rule the learned tables found at that point (results/feedback_search.csv),
    every robot in the pool regime, then goes on at a tenth of the learning rate; nowhere
    else does a per-point run start from a clone."""
    from train.imitate import rule
    from train.sweep import R_INT, optimum_strategy, point_argv

    found = {float(r["r_int"]): (float(r["switch_rate"]), float(r["dr_below"]),
                                 float(r["pl_below"]))
             for r in read_csv(Path(__file__).parents[1] / "results" / "feedback_search.csv")
             if r["preset"] == "meanfield" and r["r_int"] != "all"}
    for preset in R_INT:
        for r_int in R_INT[preset]:
            for algo in ("mappo", "ippo"):
                args = parse_args(point_argv(algo, preset, r_int, 0, tmp_path))
                pool = optimum_strategy(preset, r_int) == "fixed"
                if not (pool and (algo, preset) == ("mappo", "meanfield")):
                    assert not args.imitate, (algo, preset, r_int)
                    continue
                cloned = rule(ast.literal_eval(args.imitate))
                assert list(cloned.pools) == [r_int] and cloned.crossover < min(R_INT[preset])
                f = cloned.pools[r_int]
                assert (f.switch_rate, f.dr_below, f.pl_below) == found[r_int]
                assert (args.imitate_epochs, args.critic_warmup, args.lr) == (120, 5, 1e-4)
                assert args.advantage_norm == "swarm"
    assert sum(optimum_strategy("meanfield", r) == "fixed" for r in R_INT["meanfield"]) == 3


def test_learned_policy_checks_its_robot_count(trained):
    out, _ = trained
    policy = LearnedPolicy(out / "policy.pt")
    with pytest.raises(ValueError, match="N=6"):
        policy.reset(make_config("paper_abm"), 1)
    with pytest.raises(ValueError, match="not found"):
        LearnedPolicy(out / "missing.pt")


def test_bad_training_arguments_and_resume_without_checkpoint(tmp_path, capsys):
    with pytest.raises(SystemExit):
        train_main(["--gamma", "1.5"])
    assert "--gamma must be in" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no checkpoint"):
        train(parse_args(EASY + ["--resume", "--out", str(tmp_path)]))


def test_the_cli_evaluates_a_trained_policy(trained, capsys):
    from experiments.cli import main

    out, _ = trained
    assert main(["evaluate", "--policy", str(out / "policy.pt"), "--set", "T=4.0",
                 "--set", "N=6", "--runs", "4", "--json"]) == 0
    assert '"policy": "mappo"' in capsys.readouterr().out


def test_resume_refuses_arguments_that_differ_from_the_checkpoint(tmp_path):
    args = EASY + ["--set", "T=0.5", "--total-iters", "1", "--out", str(tmp_path)]
    train(parse_args(args))
    with pytest.raises(ValueError, match="num_envs: 8 -> 4"):
        train(parse_args(args + ["--total-iters", "2", "--resume", "--num-envs", "4"]))


def test_an_actor_that_drops_a_column_does_not_read_it(tmp_path):
    train(parse_args(EASY + ["--set", "T=0.5", "--total-iters", "2", "--actor-drop", "rate_all",
                             "--out", str(tmp_path)]))
    policy = LearnedPolicy(tmp_path / "policy.pt")
    assert policy.args.actor_drop == ["rate_all"]
    obs = torch.rand(3, 6, len(OBS_FIELDS), generator=torch.Generator().manual_seed(0))
    obs[..., OBS_FIELDS.index("rate_all")] *= 0.1
    logits = policy._net(obs)
    for name, same in (("rate_all", True), ("time_fraction", True), ("rate_effective", False),
                       ("gamma", False)):
        changed = obs.clone()
        changed[..., OBS_FIELDS.index(name)] += 0.5
        assert torch.equal(policy._net(changed), logits) == same, name


def test_a_linear_lr_schedule_falls_by_lr_over_total_iters_an_iteration(tmp_path):
    args = EASY + ["--set", "T=0.5", "--total-iters", "4", "--lr", "4e-3"]
    linear = train(parse_args(args + ["--lr-schedule", "linear", "--out", str(tmp_path / "l")]))
    constant = train(parse_args(args + ["--out", str(tmp_path / "c")]))
    assert [r["lr"] for r in linear] == pytest.approx([4e-3, 3e-3, 2e-3, 1e-3], rel=1e-9)
    assert [r["lr"] for r in constant] == pytest.approx([4e-3] * 4, rel=1e-12)
    # both runs update at 4e-3 first, so they collect the same second batch; its update is
    # the first at another rate
    assert linear[1]["productivity"] == constant[1]["productivity"]
    assert linear[1]["loss_after"] != constant[1]["loss_after"]


def test_an_interrupted_linear_schedule_resumes_where_it_stopped(tmp_path, monkeypatch):
    import train.mappo as mappo

    args = EASY + ["--set", "T=1.0", "--total-iters", "4", "--checkpoint-every", "2",
                   "--lr-schedule", "linear"]
    whole = train(parse_args(args + ["--out", str(tmp_path / "a")]))
    save = mappo._save

    def save_then_stop(path, payload):  # Ctrl-C right after the checkpoint of iteration 2
        save(path, payload)
        if payload.get("iteration") == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(mappo, "_save", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        train(parse_args(args + ["--out", str(tmp_path / "b")]))
    monkeypatch.setattr(mappo, "_save", save)
    resumed = train(parse_args(args + ["--out", str(tmp_path / "b"), "--resume"]))
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in rows]  # noqa: E731
    assert strip(resumed) == strip(whole)
    assert [r["lr"] for r in resumed] == pytest.approx([1e-3 * k for k in (3, 2.25, 1.5, 0.75)])
    # more iterations would be another schedule, not the rest of this one
    with pytest.raises(ValueError, match="total_iters: 4 -> 6"):
        train(parse_args(args + ["--out", str(tmp_path / "b"), "--resume", "--total-iters", "6"]))


@pytest.mark.parametrize("argv, message", [
    (["--preset", "nope"], "invalid choice: 'nope'"),
    (["--set", "r_int=-3"], "r_int=-3 out of range"),
    (["--set", "r_int"], "--set takes FIELD=VALUE"),
    (["--preset", "cylinder10", "--reward-scale", "optimum"], "needs a well-mixed config"),
    (["--reward-scale", "share"], "invalid choice: 'share'"),
    (["--lr-schedule", "cosine"], "invalid choice: 'cosine'"),
    (["--actor-drop", "rate_memory"], "actor_drop=['rate_memory']: not observation columns "
     "of this config; allowed: gamma, lost"),
    ([f"--actor-drop={name}" for name in OBS_FIELDS], "names every column the actor could "
     "read (gamma, lost, mode_DR"),
])
def test_training_config_errors_are_usage_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        train_main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_learned_results_pool_the_seeds_and_state_the_ratios(tmp_path, monkeypatch):
    from experiments import learned
    from sacrifice_env.analytic import analytic_optimum
    from sacrifice_env.outputs import csv_text
    from train.sweep import GENERAL, train_point

    fast = ["--set", "T=5.0", "--train-T", "2.5", "--num-envs", "2", "--total-iters", "1",
            "--eval-runs", "2"]
    for seed in (0, 1):
        train_point("mappo", "meanfield", 0.3, seed, tmp_path / "policies", tmp_path / "w", fast)
    general = train_point("mappo", "meanfield", GENERAL, 0, tmp_path / "policies",
                          tmp_path / "w", fast)
    assert general.name == "mappo_meanfield_general_seed0.pt"
    assert files.load(general, "policy")["args"]["train_set"] == ["r_int_range=(0.01,100)"]
    from baselines import feedback

    monkeypatch.setattr(learned, "EVAL_RUNS", {"meanfield": 3, "paper_abm": 3})
    monkeypatch.setattr(learned, "SEARCH_RUNS", 1)
    monkeypatch.setattr(feedback, "SWITCH_RATES", (1.0,))
    monkeypatch.setattr(feedback, "COUNTS", (0.0, float("inf")))
    # the searches (per point and the one rule) confirm on 4 runs, not the tables' 256
    monkeypatch.setitem(learned.FEEDBACK_SEARCH, "meanfield",
                        dict(runs=2, top=2, confirm_runs=4))
    from baselines.feedback import FeedbackSwitching

    one_rule = "switch_rate=4 dr_below=0.06 pl_below=0.06"
    rows = learned._point("meanfield", 0.3, str(tmp_path / "policies"), universal=one_rule)
    by = {r["strategy"]: r for r in rows}
    # every baseline, MAPPO (also deciding at its robots' events) and the generalist; no
    # IPPO trained
    assert set(by) == {"optimal_fixed", "best_fixed_sim", "individual", "adaptive", "feedback",
                       "individual_grid", "feedback_universal", "mappo", "mappo_events",
                       "generalist"}
    per_point = sorted((tmp_path / "policies").glob("mappo_meanfield_rint0.3_seed*.pt"))
    for name, events in (("mappo", False), ("mappo_events", True)):
        pooled = np.concatenate([evaluate(LearnedPolicy(f, events=events), make_config(
            "meanfield", r_int=0.3), 3, seed=learned.EVAL_SEED).steady for f in per_point])
        assert by[name]["sim_steady_mean"] == pytest.approx(float(pooled.mean()), rel=1e-9)
        assert by[name]["training_seeds"] == "0 1"
    # the one-rule feedback row is that rule, simulated as the baselines are
    cfg = make_config("meanfield", r_int=0.3)
    alone = evaluate(FeedbackSwitching(4.0, 0.06, 0.06), cfg, 3, seed=learned.EVAL_SEED)
    assert by["feedback_universal"]["parameters"] == one_rule
    assert by["feedback_universal"]["sim_steady_mean"] == pytest.approx(
        float(alone.steady.mean()), rel=1e-6)
    # individual switching on the recipe's grid, a decision every 2 s: eq. 6's cycle + 2 s
    assert by["individual_grid"]["parameters"] == "decision_every=2"
    assert by["individual_grid"]["analytic"] == pytest.approx(25 / 127)
    assert by["generalist"]["runs"] == 3 and by["generalist"]["training_seeds"] == "0"
    assert by["feedback"]["parameters"].startswith("switch_rate=1 ")
    assert by["best_fixed_sim"]["parameters"].startswith("n_pl=")
    opt = float(analytic_optimum(30, 0.04, 0.3, 100.0).productivity)
    assert all(r["optimum"] == opt for r in rows)
    mappo = by["mappo"]
    assert mappo["runs"] == 6 and mappo["training_seeds"] == "0 1"
    seed_means = [float(x) for x in mappo["seed_means"].split()]
    assert abs(np.mean(seed_means) - mappo["sim_steady_mean"]) < 1e-4  # equal runs per seed
    assert mappo["sim_to_optimum"] == mappo["sim_steady_mean"] / opt
    (tmp_path / "learned_meanfield.csv").write_text(csv_text(rows, "test"))
    learned.plot(tmp_path)
    assert (tmp_path / "fig4b_learned.png").stat().st_size > 10_000
    text = "\n".join(learned.readme_section(tmp_path))
    expected = f"{mappo['sim_steady_mean'] / by['adaptive']['sim_steady_mean']:.3f}"
    assert f"| {mappo['sim_to_optimum']:.3f} | {expected} |" in text
    assert "not trained" in text  # IPPO
    assert "| generalist / optimum |" in text
    # the rules that do not know r_int, as fractions of the optimum, beside the best per-point
    # baseline
    ratios = [by[s]["sim_steady_mean"] / opt
              for s in ("adaptive", "feedback_universal", "generalist")]
    best = max(by[s]["sim_steady_mean"] for s in learned.BASELINE_ROWS) / opt
    assert "| 0.3 | " + " | ".join(f"{v:.3f}" for v in ratios + [best]) + " | " in text
    assert f"all of the preset's points ({one_rule})" in text
    # the decision grid's table (the optimum at 0.3 is individual switching), MAPPO against it
    grid = by["individual_grid"]
    assert (f"| {mappo['sim_steady_mean'] / grid['sim_steady_mean']:.3f} |  |" in text)
    assert f"| {grid['analytic']:.4f} |" in text
    # the events' table: the same actors on their grid and deciding at events too
    events = by["mappo_events"]
    to_best = events["sim_steady_mean"] / (best * opt)
    assert (f"| 0.3 | {mappo['sim_to_optimum']:.3f} | {events['sim_to_optimum']:.3f} | "
            f"{to_best:.3f} |" in text)
    gen = by["generalist"]
    assert f"| {gen['sim_to_optimum']:.3f} | {gen['sim_steady_mean'] / by['adaptive']['sim_steady_mean']:.3f} |" in text
    # the training-cost table, from the logs: the sweep's meanfield MAPPO recipe decides every
    # 2 s, so 2.5 s training episodes of 2 swarms are 4 frames
    assert "2 mappo meanfield | 1 x 4" in text
    assert "1 mappo meanfield generalist | 1 x 4" in text
    # the whole step, here in this process: the CSV it writes holds the rows of _point
    monkeypatch.setattr(learned, "_grid", lambda: {"meanfield": (0.3,)})
    monkeypatch.setattr(learned, "PRESETS", ("meanfield",))
    (tmp_path / "learned_meanfield.csv").unlink()
    by_preset = learned.learned(tmp_path, policies=tmp_path / "policies", workers=1)
    assert [r["strategy"] for r in by_preset["meanfield"]] == [r["strategy"] for r in rows]
    written = learned.read(tmp_path, "meanfield")
    assert float(written[(0.3, "mappo")]["sim_steady_mean"]) == pytest.approx(mappo["sim_steady_mean"])


def test_a_policy_trained_with_a_decision_interval_acts_only_on_its_grid():
    from train.mappo import Args, build_modules
    from train.policy import ActorPolicy

    cfg = make_config("meanfield", N=5)
    actor, _ = build_modules(5, Args(switch_prior=0.999))
    policy = ActorPolicy(actor, 5, decision_steps=4)
    policy.reset(cfg, 64, torch.Generator().manual_seed(0))
    obs = torch.zeros(64, 5, len(OBS_FIELDS))
    acted = [bool(policy.act(obs).any()) for _ in range(12)]
    assert acted == [k % 4 == 0 for k in range(12)]
    policy.reset(cfg, 64, torch.Generator().manual_seed(0))  # reset restarts the grid
    assert bool(policy.act(obs).any())


def test_a_policy_deciding_at_events_acts_off_its_grid_only_for_robots_with_one():
    from train.mappo import Args, build_modules
    from train.policy import ActorPolicy

    cfg = make_config("meanfield", N=5)
    lost, pl = OBS_FIELDS.index("lost"), OBS_FIELDS.index("mode_PL")
    steps = [torch.zeros(8, 5, len(OBS_FIELDS)) for _ in range(5)]
    steps[0][:, 3, lost] = 1.0  # robot 3 is lost from the start: never an event
    for obs in steps[1:]:
        obs[:, 3, lost] = 1.0
        obs[:, 0, lost] = 1.0  # robot 0 is first seen lost at step 1
    for obs in steps[2:]:
        obs[:, 2, pl] = 1.0  # robot 2's PL-dagger ends at step 2
    actor, _ = build_modules(5, Args(switch_prior=0.999))  # every decision switches, greedily
    with pytest.raises(ValueError, match="events='yes' out of range"):
        ActorPolicy(actor, 5, events="yes")
    for events in (False, True):
        policy = ActorPolicy(actor, 5, greedy=True, decision_steps=4, events=events)
        for _ in range(2):  # the same again after a reset, which restarts the grid
            policy.reset(cfg, 8)
            acted = [policy.act(obs) for obs in steps]
            switched = [sorted({int(i) for i in a.nonzero()[:, 1]}) for a in acted]
            assert all(bool(a.all(0).eq(a.any(0)).all()) for a in acted)  # alike in every swarm
            assert switched == ([[0, 1, 2, 3, 4], [0], [2], [], [0, 1, 2, 3, 4]] if events
                                else [[0, 1, 2, 3, 4], [], [], [], [0, 1, 2, 3, 4]])
    # sampled, an event's decision has the probability of a grid decision
    actor, _ = build_modules(5, Args(switch_prior=0.6))
    policy = ActorPolicy(actor, 5, decision_steps=4, events=True)
    B = 4000
    policy.reset(cfg, B, torch.Generator().manual_seed(0))
    obs = torch.zeros(B, 5, len(OBS_FIELDS))
    with torch.no_grad():
        p = float(torch.softmax(policy._net(obs[:1]), -1)[0, 0, 1])
    policy.act(obs)
    obs = obs.clone()
    obs[:, 0, lost] = 1.0
    acted = policy.act(obs)
    assert not acted[:, 1:].any()
    assert abs(acted[:, 0].double().mean() - p) < 5 * (p * (1 - p) / B) ** 0.5


def test_decision_interval_training_runs_and_evaluates_on_its_grid(tmp_path):
    rows = train(parse_args(["--preset", "meanfield", "--set", "T=20.0", "--set", "N=5",
                             "--num-envs", "2", "--total-iters", "1", "--decision-every", "2",
                             "--out", str(tmp_path)]))
    # 20 s of 2 s decisions: 10 frames per swarm
    assert rows[0]["frames"] == 20
    policy = LearnedPolicy(tmp_path / "policy.pt")
    assert policy.decision_steps == 8 and policy.args.obs_scale == "count"


def test_a_policy_keeps_its_decision_grid_in_units_of_tau_p_on_another_config(tmp_path):
    train(parse_args(["--preset", "meanfield", "--set", "T=20.0", "--set", "N=5",
                      "--num-envs", "2", "--total-iters", "1", "--decision-every", "2",
                      "--switch-prior", "0.9", "--out", str(tmp_path)]))
    policy = LearnedPolicy(tmp_path / "policy.pt")
    B, runs = 4000, 5 * 4000
    obs = torch.zeros(B, 5, len(OBS_FIELDS))
    with torch.no_grad():  # the actor's switching probability over its trained 2 s decision
        p = float(torch.softmax(policy._net(obs[:1]), -1)[0, 0, 1])
    assert 0.5 < p < 0.98  # far from a linear recut (p * 0.1) and from 1

    def decisions(cfg, steps, greedy=False):
        policy.greedy = greedy
        policy.reset(cfg, B, torch.Generator().manual_seed(0))
        acted = [policy.act(obs) for _ in range(steps)]
        return acted[0].float().mean().item(), [bool(a.any()) for a in acted[1:]]

    def close(freq, q):  # four standard errors of a frequency over `runs` robots
        return abs(freq - q) < 4 * (q * (1 - q) / runs) ** 0.5

    # tau_p a tenth of the training's: 2 s of tau_p = 100 s is 0.2 s, 4 steps of 0.05 s, and
    # the probability over 0.2 s is the one the trained 2 s stands for, 1 - (1 - p) ** 0.1
    short = make_config("meanfield", N=5, T=20.0, tau_p=10.0, dt=0.05)
    freq, between = decisions(short, 8)
    assert policy.decision_steps == 4 and between == [False, False, False, True, False, False, False]
    assert close(freq, 1 - (1 - p) ** 0.1) and not close(freq, p)
    assert decisions(short, 1, greedy=True)[0] == float(1 - (1 - p) ** 0.1 > 0.5)
    # twice the training's tau_p: decisions of 4 s, 16 steps, 1 - (1 - p) ** 2
    freq, between = decisions(make_config("meanfield", N=5, T=20.0, tau_p=200.0), 17)
    assert policy.decision_steps == 16 and between == [False] * 15 + [True]
    assert close(freq, 1 - (1 - p) ** 2)
    # back on the training's tau_p and dt: its own grid and probability
    freq, between = decisions(make_config("meanfield", N=5, T=20.0), 8)
    assert policy.decision_steps == 8 and not any(between) and close(freq, p)
    assert decisions(make_config("meanfield", N=5, T=20.0), 1, greedy=True)[0] == 1.0


def test_learning_curves_and_time_to_95_percent_from_the_training_logs(tmp_path):
    from experiments import learned
    from sacrifice_env.outputs import csv_text

    policies = tmp_path / "policies"
    policies.mkdir()
    # two seeds at one point: the first reaches 0.95 of the optimum at iteration 10
    for seed, evals in ((0, {5: 0.5, 10: 0.96, 15: 0.97}), (1, {5: 0.4, 10: 0.8, 15: 0.9})):
        rows = [{"iteration": k, "frames": 100 * k, "seconds": 2.0, "collect_fps": 1.0,
                 "train_fps": 1.0, "eval_steady": 0.2 * evals[k] if k in evals else "",
                 "optimum": 0.2 if k in evals else ""} for k in range(1, 16)]
        text = csv_text(rows, "test").split("\n", 1)[1]  # a log has no provenance line
        (policies / f"mappo_meanfield_rint1_seed{seed}.log.csv").write_text(text)
    data = learned.curves(policies, "meanfield")
    assert list(data) == [("mappo", 1.0)]
    first, second = data[("mappo", 1.0)]
    assert [p["iteration"] for p in first] == [5, 10, 15]
    hit = learned.first_at(first, 0.95)
    assert hit["frames"] == 1000 and hit["seconds"] == 20.0
    assert learned.first_at(second, 0.95) is None
    learned.plot_curves(tmp_path)
    assert (tmp_path / "learning_curves.png").stat().st_size > 10_000
    text = "\n".join(learned.readme_section(tmp_path))
    assert "| mappo | 1 | 1 of 2 | 1,000 - | 20 - | 0.970 0.900 |" in text


def test_the_action_mask_takes_pl_dagger_robots_out_of_the_policy_gradient():
    from tensordict import TensorDict

    from train.mappo import Args, build_modules

    actor, _ = build_modules(4, Args(switch_prior=0.5))
    obs = torch.rand(64, 4, len(OBS_FIELDS))
    mask = torch.ones(64, 4, 2, dtype=torch.bool)
    mask[:, :2, 1] = False  # robots 0 and 1 in PL_dagger: only "keep" allowed
    td = actor(TensorDict({"agents": TensorDict({"observation": obs, "action_mask": mask},
                                                batch_size=[64, 4])}, batch_size=[64]))
    action, log_prob = td["agents", "action"], td["agents", "action_log_prob"]
    assert not action[:, :2].any() and action[:, 2:].any()  # prior 0.5: free robots switch
    assert torch.all(log_prob[:, :2] == 0)
    # the masked robots' log-probabilities carry no gradient at all
    log_prob[:, :2].sum().backward()
    assert all(p.grad is None or not p.grad.any() for p in actor.parameters())
    # without the mask the same robots would switch and carry the gradient
    plain, _ = build_modules(4, Args(switch_prior=0.5, action_mask=False))
    td = plain(TensorDict({"agents": TensorDict({"observation": obs}, batch_size=[64, 4])},
                          batch_size=[64]))
    assert td["agents", "action"][:, :2].any()


def test_select_best_keeps_the_actor_of_the_best_evaluation(tmp_path):
    args = EASY + ["--set", "T=1.0", "--eval-every", "1", "--eval-runs", "4",
                   "--lr", "3e-2"]
    rows = train(parse_args(args + ["--total-iters", "4", "--select", "best",
                                    "--out", str(tmp_path / "best")]))
    scores = [r["eval_steady"] for r in rows]
    chosen = scores.index(max(scores)) + 1
    assert chosen < 4  # at this learning rate the actor overshoots after its best iteration
    assert [r["selected"] for r in rows] == [int(i + 1 == chosen) for i in range(4)]
    saved = torch.load(tmp_path / "best" / "policy.pt", weights_only=True)
    assert saved["iteration"] == chosen
    # training is deterministic: a run stopped at the chosen iteration ends with that actor
    train(parse_args(args + ["--total-iters", str(chosen), "--out", str(tmp_path / "short")]))
    short = torch.load(tmp_path / "short" / "policy.pt", weights_only=True)["actor"]
    short = files.tensors(short)
    assert all(torch.equal(saved["actor"][k], short[k]) for k in short)
    with pytest.raises(SystemExit):
        parse_args(EASY + ["--select", "best"])  # nothing to choose from without evaluations


def test_select_runs_chooses_on_its_own_scores_and_leaves_the_training_alone(tmp_path):
    from train.mappo import SELECT_SEED

    args = EASY + ["--set", "T=1.0", "--eval-every", "1", "--eval-runs", "2", "--lr", "3e-2",
                   "--total-iters", "4", "--select", "best", "--seed", "3"]
    plain = train(parse_args(args + ["--out", str(tmp_path / "plain")]))
    rows = train(parse_args(args + ["--select-runs", "6", "--out", str(tmp_path / "more")]))
    # the extra scoring draws nothing from training's generators: every trained and
    # periodically evaluated number is the run's without it
    kept = [k for k in plain[0] if k not in TIMING_KEYS + ("selected",)]
    assert [[r[k] for k in kept] for r in rows] == [[r[k] for k in kept] for r in plain]
    scores = [r["select_steady"] for r in rows]
    chosen = scores.index(max(scores)) + 1
    assert [r["selected"] for r in rows] == [int(i + 1 == chosen) for i in range(4)]
    # at this seed two runs an evaluation and six of one seed rank the actors differently
    assert chosen != [r["selected"] for r in plain].index(1) + 1
    cfg = make_config("paper_abm", T=1.0, N=6)
    again = evaluate(LearnedPolicy(tmp_path / "more" / "policy.pt"), cfg, 6, seed=SELECT_SEED)
    assert rows[chosen - 1]["select_steady"] == pytest.approx(again.steady_summary.mean)
    assert all(r["select_ci95"] > 0 for r in rows)


@pytest.mark.parametrize("extra, message", [
    (["--select-runs", "8"], "--select-runs needs --select best"),
    (["--eval-every", "1", "--select", "best", "--select-runs", "-1"], "--select-runs must be"),
])
def test_select_runs_is_checked(extra, message, capsys):
    with pytest.raises(SystemExit):
        parse_args(EASY + extra)
    assert message in capsys.readouterr().err


def test_evaluation_at_several_r_int_scores_the_mean_fraction_and_selects_by_it(tmp_path):
    from sacrifice_env.analytic import analytic_optimum

    args = EASY + ["--set", "T=1.0", "--eval-every", "1", "--eval-runs", "2", "--lr", "3e-2",
                   "--eval-r-int", "3", "30", "--total-iters", "3", "--select", "best",
                   "--out", str(tmp_path)]
    rows = train(parse_args(args))
    for row in rows:
        assert row["eval_score"] == pytest.approx((row["eval_rint3"] + row["eval_rint30"]) / 2)
    scores = [r["eval_score"] for r in rows]
    chosen = scores.index(max(scores)) + 1
    assert [r["selected"] for r in rows] == [int(i + 1 == chosen) for i in range(3)]
    # the chosen actor, evaluated again on that iteration's seed, gives its logged fraction
    cfg = make_config("paper_abm", T=1.0, N=6, r_int=30.0)
    steady = evaluate(LearnedPolicy(tmp_path / "policy.pt"), cfg, 2, seed=10_000 + chosen)
    optimum = analytic_optimum(cfg.N, cfg.r_L, 30.0, cfg.tau_p).productivity
    assert rows[chosen - 1]["eval_rint30"] == pytest.approx(
        steady.steady_summary.mean / float(optimum))


def test_select_by_worst_picks_the_highest_floor_and_never_a_warm_up_actor(tmp_path):
    args = EASY + ["--set", "T=1.0", "--eval-every", "1", "--eval-runs", "2", "--lr", "3e-2",
                   "--eval-r-int", "3", "30", "--total-iters", "4", "--select", "best",
                   "--select-by", "worst", "--critic-warmup", "1", "--out", str(tmp_path)]
    rows = train(parse_args(args))
    for row in rows:
        assert row["eval_worst"] == min(row["eval_rint3"], row["eval_rint30"])
    # iteration 1 trains the critic alone: its actor is the start, whatever its score
    floors = [r["eval_worst"] for r in rows[1:]]
    chosen = floors.index(max(floors)) + 2
    assert [r["selected"] for r in rows] == [int(r["iteration"] == chosen) for r in rows]
    assert torch.load(tmp_path / "policy.pt", weights_only=False)["iteration"] == chosen


@pytest.mark.parametrize("extra", [
    ["--select-by", "worst", "--eval-every", "1", "--select", "best"],  # no --eval-r-int
    ["--select-by", "worst", "--eval-every", "1", "--eval-r-int", "3"],  # --select last
])
def test_select_by_worst_needs_rates_and_a_choice(extra, capsys):
    with pytest.raises(SystemExit):
        parse_args(EASY + extra)
    assert "--select-by worst needs --select best and --eval-r-int" in capsys.readouterr().err


def test_a_repeated_eval_r_int_adds_its_rates():
    args = parse_args(EASY + ["--eval-every", "1", "--eval-r-int", "3", "30",
                              "--eval-r-int", "10"])
    assert args.eval_r_int == [3.0, 30.0, 10.0]


@pytest.mark.parametrize("argv, message", [
    (EASY + ["--eval-r-int", "1"], "--eval-r-int needs --eval-every"),
    (EASY + ["--eval-every", "1", "--eval-r-int", "-1"], "r_int=-1.0 out of range"),
    (["--preset", "cylinder10", "--eval-every", "1", "--eval-r-int", "1"], "well-mixed"),
])
def test_bad_evaluation_rates_are_usage_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        parse_args(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_the_feedback_cache_keeps_older_rows_and_keys_spatial_and_one_rule_searches(
        tmp_path, monkeypatch):
    from baselines.feedback import FeedbackSwitching, SearchResult
    from experiments import learned
    from sacrifice_env.outputs import csv_text, read_csv, write_atomic

    cache = tmp_path / "feedback_search.csv"
    # a row as the cache held it before the search had a metric
    write_atomic(cache, csv_text([{"preset": "meanfield", "r_int": "0.3", "switch_rate": "1.0",
                                   "dr_below": "0.16", "pl_below": "0.96",
                                   "search_steady": "0.20259", "candidates": 2527}], "old"))
    cfg = make_config("cylinder10")
    found = SearchResult(FeedbackSwitching(0.3, 0.05, 0.1), 0.47, 18, "episode")
    learned._add_to_cache(cache, learned._search_key(cfg), found)
    rows = read_csv(cache)
    assert [(r["preset"], r["r_int"], r["metric"]) for r in rows] == [
        ("cylinder10", "", "episode"), ("meanfield", "0.3", "steady")]
    assert rows[1]["search_score"] == "0.20259" and "search_steady" not in rows[1]
    # read back without searching again
    policy = learned.feedback_policy(cfg, str(cache)).policy
    assert (policy.switch_rate, policy.dr_below, policy.pl_below) == (0.3, 0.05, 0.1)
    # the one rule for a whole preset: r_int "all", after the preset's points, read back
    # without the minutes of search_all
    one = SearchResult(FeedbackSwitching(4.0, 0.06, 0.06), 0.81, 2527)
    learned._add_to_cache(cache, ("meanfield", learned.ALL_POINTS), one)
    learned._add_to_cache(cache, ("meanfield", "100"), found)
    assert [(r["preset"], r["r_int"]) for r in read_csv(cache)] == [
        ("cylinder10", ""), ("meanfield", "0.3"), ("meanfield", "100"), ("meanfield", "all")]
    monkeypatch.setattr("baselines.feedback.search_all", lambda *a, **k: 1 / 0)
    policy = learned.universal_policy("meanfield", str(cache)).policy
    assert (policy.switch_rate, policy.dr_below, policy.pl_below) == (4.0, 0.06, 0.06)


def test_per_swarm_advantage_standardisation_weighs_every_swarm_alike():
    from train.mappo import _standardise_per_swarm

    # two swarms, 3 decisions x 2 robots: the second's advantages are 100 times smaller
    first = torch.tensor([[1.0, -1.0], [3.0, 1.0], [-2.0, 4.0]])
    adv = torch.stack([first, first / 100]).unsqueeze(-1)
    out = _standardise_per_swarm(adv)
    assert out.shape == adv.shape
    for swarm in out:
        assert abs(float(swarm.mean())) < 1e-6 and abs(float(swarm.std()) - 1) < 1e-6
    # within a swarm the order and the ratios of the deviations are kept, so both swarms
    # end up with the same standardised values; the batch-wide standardisation would
    # leave the second swarm's all but equal
    assert torch.allclose(out[0], out[1], atol=1e-5)
    expected = (first - first.mean()) / first.std()
    assert torch.allclose(out[0, ..., 0], expected, atol=1e-6)
    batch_wide = (adv - adv.mean()) / adv.std()
    assert float(batch_wide[1].std()) < 0.05


def test_the_advantage_normalisation_option_is_recorded_and_checked(tmp_path, capsys):
    out = tmp_path / "swarm"
    train(parse_args(EASY + ["--set", "T=1.0", "--total-iters", "2", "--advantage-norm",
                             "swarm", "--out", str(out)]))
    assert LearnedPolicy(out / "policy.pt").args.advantage_norm == "swarm"
    with pytest.raises(SystemExit):
        parse_args(EASY + ["--advantage-norm", "robot"])
    assert "--advantage-norm" in capsys.readouterr().err
    # files written before the option existed were trained with the batch-wide one
    from train.args import saved_args
    assert saved_args({"preset": "meanfield"}, "old.pt").advantage_norm == "batch"


def test_every_run_of_the_sweep_trains_on_one_recipe_in_units_of_tau_p(tmp_path):
    from train import sweep

    def parsed(algo, preset, r_int):
        argv = ["--preset", preset, "--out", str(tmp_path), *sweep.settings(algo, preset, r_int)]
        return parse_args(argv)

    runs = [(a, p, r) for p in sweep.R_INT for a in sweep.ALGOS for r in sweep.R_INT[p]]
    runs += [(a, p, None) for p in sweep.SPATIAL for a in sweep.SPATIAL_ALGOS]
    for algo, preset, r_int in runs:
        args = parsed(algo, preset, r_int)
        assert (args.minibatch, args.total_iters, args.select) == (1024, 40, "best")
        assert (args.gamma, args.lmbda, args.switch_prior) == (0.995, 0.99, 0.08)
        # a decision every tau_p / 50, and 16,000 frames (swarm-decisions) an iteration
        tau_p = make_config(preset).tau_p
        assert args.decision_every == pytest.approx(tau_p / 50), (algo, preset)
        T = args.train_T or make_config(preset).T
        assert args.num_envs * round(T / args.decision_every) == 16_000, (algo, preset)
    general = parsed("mappo", "meanfield", sweep.GENERAL)
    assert (general.minibatch, general.total_iters, general.select) == (1024, 30, "best")
    # MAPPO chooses on 256 runs at the meanfield points only; everything else on its 16
    for algo, preset, r_int in runs:
        expected = 256 if (algo, preset) == ("mappo", "meanfield") else 0
        assert parsed(algo, preset, r_int).select_runs == expected, (algo, preset, r_int)
    # the cloned generalists on 32 runs at each point of the sweep, the other on its 16
    assert general.select_runs == 32
    assert parsed("mappo", "meanfield", sweep.GENERAL_OBS).select_runs == 0


def test_ten_times_the_entropy_bonus_where_the_optimum_is_individual(
        tmp_path):
    from sacrifice_env.analytic import analytic_optimum
    from train import sweep
    from train.args import Args

    def entropy(algo, preset, r_int):
        argv = ["--preset", preset, "--out", str(tmp_path), *sweep.settings(algo, preset, r_int)]
        return parse_args(argv).entropy

    seen = set()
    for preset, grid in sweep.R_INT.items():
        for r_int in grid:
            cfg = make_config(preset, r_int=r_int)
            # the regime from eqs. 1-3 and 6 directly: individual switching beats the best pool
            optimum = analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p)
            individual = optimum.by_strategy["individual"] >= optimum.productivity * (1 - 1e-12)
            seen.add(bool(individual))
            assert entropy("ippo", preset, r_int) == (
                10 * Args.entropy if individual else Args.entropy), (preset, r_int)
            # MAPPO takes it on meanfield only; on paper_abm it keeps the shared bonus
            assert entropy("mappo", preset, r_int) == (
                10 * Args.entropy if individual and preset == "meanfield" else Args.entropy), (
                preset, r_int)
    assert seen == {True, False}  # the grids span the crossover, so both branches are taken
    # the crossover of meanfield (Fig. 4) lies between 0.7 and 1
    assert entropy("ippo", "meanfield", 0.7) == 0.01 and entropy("ippo", "meanfield", 1.0) == 0.001
    assert entropy("mappo", "meanfield", 0.7) == 0.01 and entropy("mappo", "meanfield", 1.0) == 0.001
    assert entropy("mappo", "paper_abm", 3.0) == Args.entropy
    # the flags every point shares (no r_int) take the shared bonus, for either algorithm
    assert entropy("mappo", "meanfield", None) == entropy("ippo", "meanfield", None) == Args.entropy
    # paper_abm's individual-switching points take it too, and its pool points do not
    assert entropy("ippo", "paper_abm", 3.0) == 10 * Args.entropy
    assert entropy("ippo", "paper_abm", 10.0) == Args.entropy
    # the individual-reward runs of the dilemma keep the shared bonus
    individual = parse_args(["--preset", "meanfield", "--out", str(tmp_path), *sweep.settings(
        "ippo", "meanfield", 0.3, sweep.INDIVIDUAL), "--no-mappo"])
    assert individual.entropy == Args.entropy
