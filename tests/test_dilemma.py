"""The sacrifice dilemma (issue #14, scenario 6): individual-reward training and its report."""

from __future__ import annotations

import pytest
import torch

from baselines import FixedModes
from sacrifice_env import OBS_DIM, make_config
from sacrifice_env.evaluate import evaluate
from sacrifice_env.state import AgentState
from train.mappo import Args, build_modules, parse_args


def test_the_agent_critic_gives_each_robot_its_own_value_from_its_observation_and_the_mean():
    _, critic = build_modules(5, Args(mappo=True, critic_input="agent", hidden=16))
    net = critic.module
    obs = torch.rand(3, 5, OBS_DIM)
    values = net(obs)
    assert values.shape == (3, 5, 1)
    # robots with different observations get different values
    assert not torch.allclose(values[:, 0], values[:, 1])
    # reordering the robots reorders the values and changes nothing else (the swarm's
    # part is the mean over robots)
    order = torch.tensor([4, 2, 0, 1, 3])
    assert torch.allclose(net(obs[:, order]), values[:, order], atol=1e-6)
    # a robot's value depends on the others only through their mean
    other = obs.clone()
    other[:, 1], other[:, 2] = obs[:, 2], obs[:, 1]
    assert torch.allclose(net(other)[:, 0], values[:, 0], atol=1e-6)
    # the mean critic, by contrast, gives every robot one value
    _, mean_critic = build_modules(5, Args(mappo=True, critic_input="mean", hidden=16))
    shared = mean_critic.module(obs)
    assert torch.equal(shared, shared[:, :1].expand_as(shared))


def test_mappo_with_individual_rewards_needs_the_agent_critic(tmp_path, capsys):
    base = ["--preset", "meanfield", "--set", "reward=individual", "--out", str(tmp_path)]
    for critic in ("mean", "concat"):
        with pytest.raises(SystemExit):
            parse_args(base + ["--critic-input", critic])
        err = capsys.readouterr().err
        assert "--critic-input agent" in err and "individual" in err
    assert parse_args(base + ["--critic-input", "agent"]).critic_input == "agent"
    # IPPO's critic reads each robot's own observation anyway
    assert not parse_args(base + ["--no-mappo"]).mappo


def test_the_sweep_trains_the_dilemma_with_individual_rewards_under_their_own_names(tmp_path):
    from train import sweep

    for algo in sweep.ALGOS:
        for r_int in sweep.DILEMMA["meanfield"]:
            flags = sweep.settings(algo, "meanfield", r_int, sweep.INDIVIDUAL)
            args = parse_args(["--preset", "meanfield", "--out", str(tmp_path), *flags,
                               *(["--no-mappo"] if algo == "ippo" else [])])
            team = parse_args(["--preset", "meanfield", "--out", str(tmp_path),
                               *sweep.settings(algo, "meanfield", r_int),
                               *(["--no-mappo"] if algo == "ippo" else [])])
            assert "reward=individual" in args.set
            assert args.critic_input == ("agent" if algo == "mappo" else team.critic_input)
            # the rest of the recipe is the team runs'
            for name in ("total_iters", "minibatch", "gamma", "lmbda", "switch_prior",
                         "decision_every", "train_T", "num_envs"):
                assert getattr(args, name) == getattr(team, name), name
            names = {sweep.run_name(algo, "meanfield", r_int, 0, reward)
                     for reward in ("team", sweep.INDIVIDUAL)}
            assert len(names) == 2


def test_sweep_dilemma_selects_only_the_individual_reward_runs(tmp_path, capsys):
    from train import sweep

    with pytest.raises(SystemExit):
        sweep.main(["--dilemma", "--generalist", "--policies", str(tmp_path)])
    assert "--dilemma" in capsys.readouterr().err
    fast = "--set T=4.0 --train-T 2 --num-envs 2 --total-iters 1 --eval-runs 2 --eval-every 1"
    code = sweep.main(["--dilemma", "--algo", "ippo", "--seeds", "5", "--policies",
                       str(tmp_path / "pol"), "--work", str(tmp_path / "work"),
                       "--train-args", fast])
    assert code == 0
    made = sorted(p.name for p in (tmp_path / "pol").glob("*.pt"))
    assert made == [f"ippo_meanfield_rint{r:g}_individual_seed5.pt"
                    for r in sorted(sweep.DILEMMA["meanfield"])]
    saved = torch.load(tmp_path / "pol" / made[0], weights_only=False)
    assert saved["config"]["reward"] == "individual"


def test_steady_occupancy_counts_the_robot_steps_in_each_state():
    cfg = make_config("meanfield", r_int=1.0, T=40.0)
    res = evaluate(FixedModes(3), cfg, 8, seed=0)
    occ = res.steady_occupancy
    assert occ.shape == (len(AgentState),) and occ.sum() == pytest.approx(1.0)
    # fixed roles: exactly 3 of the N robots are PLs at every step, none in PL_dagger
    assert occ[AgentState.PL] == pytest.approx(3 / cfg.N)
    assert occ[AgentState.PL_dagger] == 0
    # the not-lost DRs are what the steady productivity counts
    assert occ[AgentState.DR_NotLost] == pytest.approx(res.steady.mean())


def test_the_dilemma_report_pools_seeds_and_prices_selfishness(tmp_path):
    from experiments.dilemma import dilemma, readme_section
    from train import sweep

    policies = tmp_path / "policies"
    fast = "--set T=4.0 --train-T 2 --num-envs 2 --total-iters 1 --eval-runs 2 --eval-every 1"
    for extra in (["--dilemma"], ["--r-int", *map(str, sweep.DILEMMA["meanfield"])]):
        assert sweep.main([*extra, "--preset", "meanfield", "--algo", "mappo", "--seeds", "1",
                           "2", "--policies", str(policies), "--work", str(tmp_path / "w"),
                           "--train-args", fast]) == 0
    # the learned tables' curves and seed counts leave the dilemma's runs out, and the
    # training costs show them apart
    from experiments import learned
    assert all(len(seeds) == 2 for seeds in learned.curves(policies, "meanfield").values())
    costs = learned.training_costs(policies)
    assert costs["mappo meanfield"]["runs"] == 4
    assert costs["mappo meanfield individual reward"]["runs"] == 4
    assert learned._seed_text(policies, "meanfield", 3).startswith(
        "MAPPO pools 2 training seeds, 6 runs")
    rows = dilemma(tmp_path, runs=3, fields={"T": 20.0})
    learned = [r for r in rows if r["reward"]]
    assert {(r["policy"], r["reward"], r["r_int"]) for r in learned} == {
        ("mappo", reward, r) for reward in ("team", "individual")
        for r in sweep.DILEMMA["meanfield"]}
    for r in learned:
        assert r["training_seeds"] == "1 2" and r["runs"] == 6
        assert 0 <= r["frac_pl"] + r["frac_pl_dagger"] + r["frac_lost"] <= 1
        assert r["to_optimum"] == pytest.approx(r["steady_mean"] / r["optimum"])
    text = "\n".join(readme_section(tmp_path))
    assert text.count("| mappo | individual |") == len(sweep.DILEMMA["meanfield"])
    assert "MAPPO at r_int = 3" in text
