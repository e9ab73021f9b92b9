"""MAPPO/IPPO training: a short smoke run, exact resume, and the trained policy as a policy."""

from __future__ import annotations

import pytest
import torch

from baselines import Policy
from sacrifice_env import make_config
from sacrifice_env.evaluate import evaluate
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
    args = EASY + ["--set", "T=1.0", "--checkpoint-every", "2"]
    whole = train(parse_args(args + ["--total-iters", "4", "--out", str(tmp_path / "a")]))
    train(parse_args(args + ["--total-iters", "2", "--out", str(tmp_path / "b")]))
    resumed = train(parse_args(args + ["--total-iters", "4", "--out", str(tmp_path / "b"),
                                       "--resume"]))
    strip = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert strip(resumed) == strip(whole)
    a = torch.load(tmp_path / "a" / "policy.pt", weights_only=False)["actor"]
    b = torch.load(tmp_path / "b" / "policy.pt", weights_only=False)["actor"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_ippo_runs_and_names_itself(tmp_path):
    train(parse_args(EASY + ["--set", "T=0.5", "--no-mappo", "--total-iters", "1",
                             "--out", str(tmp_path)]))
    assert LearnedPolicy(tmp_path / "policy.pt").name == "ippo"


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
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train(parse_args(EASY + ["--resume", "--out", str(tmp_path)]))


def test_the_cli_evaluates_a_trained_policy(trained, capsys):
    from sacrifice_env.cli import main

    out, _ = trained
    assert main(["evaluate", "--policy", str(out / "policy.pt"), "--set", "T=4.0",
                 "--set", "N=6", "--runs", "4", "--json"]) == 0
    assert '"policy": "mappo"' in capsys.readouterr().out


def test_resume_refuses_arguments_that_differ_from_the_checkpoint(tmp_path):
    args = EASY + ["--set", "T=0.5", "--total-iters", "1", "--out", str(tmp_path)]
    train(parse_args(args))
    with pytest.raises(ValueError, match="num_envs: 8 -> 4"):
        train(parse_args(args + ["--total-iters", "2", "--resume", "--num-envs", "4"]))


@pytest.mark.parametrize("argv, message", [
    (["--preset", "nope"], "invalid choice: 'nope'"),
    (["--set", "r_int=-3"], "r_int=-3 out of range"),
    (["--set", "r_int"], "--set takes FIELD=VALUE"),
])
def test_training_config_errors_are_usage_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        train_main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err
