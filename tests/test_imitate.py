"""A run's start from a hand-designed rule (``--imitate``) and the critic's warm-up: the
rule's rates against its own actions, the cloned actor against the rule on hand-built
observations, the warm-up leaving the actor alone, and the arguments refused."""

from __future__ import annotations

import math

import pytest
import torch

from baselines import FeedbackSwitching, RegimeSwitching
from conftest import regime_obs
from sacrifice_env import make_config
from train.mappo import main as train_main
from train.mappo import parse_args, train

POOLS = {1.0: (1.0, 0.005, 0.015), 3.0: (0.1, 0.01, 0.08)}
SPEC = {"pools": POOLS, "crossover": 0.8}
WINDOW = {**SPEC, "estimate": "window"}  # the rule on the paper's columns alone
WIDE = dict(observe_corrective=True, tau_memory=100.0)
# a small meanfield run on the wider observations: 10 robots, 200 s episodes, r_int drawn
# per swarm on both sides of the crossover, a decision every 2 s
SMALL = ["--set", "N=10", "--set", "T=200.0", "--set", "observe_corrective=True",
         "--set", "tau_memory=100.0", "--train-set", "r_int_range=(0.2,3.0)",
         "--num-envs", "8", "--decision-every", "2", "--minibatch", "400", "--eval-every", "0"]


def rule() -> RegimeSwitching:
    return RegimeSwitching({r: FeedbackSwitching(*p) for r, p in POOLS.items()}, 0.8)


# (state, rate_effective, rate_corrective, r_hat) and the rule's rate (1/s); N = 30 robots,
# r_hat = rate_all_memory * N / 2
CASES = [
    (("dr", 0.0, 0.0, 0.3), 0.0),       # not lost: keeps
    (("lost", 0.0, 0.0, 0.3), 4.0),     # lost below the crossover, no PL met: individual
    (("lost", 0.02, 0.02, 0.3), 0.0),   # ... but it met a PL: waits
    (("pl", 0.0, 0.0, 0.3), 4.0),       # a PL below the crossover switches back
    (("lost", 0.0, 0.0, 1.2), 1.0),     # lost above it, met nobody: the pool of r_int 1
    (("lost", 0.01, 0.01, 1.2), 0.0),   # ... met a PL: waits
    (("pl", 0.005, 0.0, 1.2), 1.0),     # a PL of the pool that met few DRs switches back
    (("pl", 0.05, 0.0, 1.2), 0.0),      # ... one that met many stays
    (("lost", 0.005, 0.0, 2.5), 0.1),   # the pool of r_int 3
]


def test_regime_rates_are_the_rates_its_actions_switch_at():
    cfg = make_config("meanfield", N=30, **WIDE)
    policy = rule()
    policy.reset(cfg, 1, torch.Generator().manual_seed(0))
    obs = regime_obs([(state, eff, corr, r_hat * 2.0 / cfg.N)
                      for (state, eff, corr, r_hat), _ in CASES])
    assert policy.rates(obs)[0].tolist() == pytest.approx([r for _, r in CASES])
    # 4,000 steps of each robot: the switching frequency within 4.5 binomial sigmas of
    # 1 - exp(-rate dt), and exactly 0 where the rate is 0
    n = 4000
    switched = torch.stack([policy.act(obs)[0] for _ in range(n)]).double().mean(0)
    for (_, rate), freq in zip(CASES, switched.tolist()):
        p = -math.expm1(-rate * cfg.dt)
        assert abs(freq - p) <= 4.5 * math.sqrt(p * (1 - p) / n), rate


def test_the_rates_need_reset_first():
    with pytest.raises(RuntimeError, match="RegimeSwitching called before reset"):
        rule().rates(torch.zeros((1, 2, 11)))


@pytest.mark.parametrize("spec, fields", [(SPEC, WIDE), (WINDOW, {})],
                         ids=["memory", "window"])
def test_the_cloned_actor_switches_as_the_rule_does_on_its_grid(spec, fields):
    # the fit lowers the cross-entropy, and on the rule's episodes of another seed the
    # actor's switching probability a decision of 2 s tracks the rule's 1 - exp(-2 rate):
    # within 0.05 on average over the robots whose action counts, below 0.05 on average
    # where the rule keeps, above 0.5 where it switches with probability above 0.5; the
    # window's rule on the paper's columns alone
    from train.imitate import IMITATE_EPISODES, clone, rollout
    from train.imitate import rule as imitated
    from train.networks import build_modules

    args = parse_args(SMALL + ["--imitate", repr(spec), "--imitate-epochs", "8"])
    cfg = make_config("meanfield", N=10, T=200.0, r_int_range=(0.2, 3.0), **fields)
    actor, _ = build_modules(10, args, cfg.window, cfg.obs_fields)
    history = clone(actor, spec, cfg, 8, 8, args.imitate_epochs, seed=0)
    assert history[-1] < 0.5 * history[0], history
    obs, want, counts = rollout(imitated(spec), cfg, 8, IMITATE_EPISODES, 8, seed=99)
    with torch.no_grad():
        got = torch.softmax(actor.module[0].module(obs), -1)[..., 1]
    assert float((got - want).abs()[counts].mean()) < 0.05
    assert float(got[counts & (want == 0)].mean()) < 0.05
    assert float(got[counts & (want > 0.5)].mean()) > 0.5


def test_critic_warmup_leaves_the_actor_as_it_starts(tmp_path):
    from train.networks import build_modules

    args = parse_args(SMALL + ["--total-iters", "2", "--critic-warmup", "2",
                               "--out", str(tmp_path)])
    rows = train(args)
    saved = torch.load(tmp_path / "policy.pt", weights_only=True)["actor"]
    cfg = make_config("meanfield", N=10, T=200.0, **WIDE)
    fresh, _ = build_modules(10, args, cfg.window, cfg.obs_fields)
    assert all(torch.equal(saved[k], v) for k, v in fresh.state_dict().items())
    assert rows[-1]["loss_critic"] < rows[0]["loss_critic"]  # the critic does learn


def test_imitate_starts_a_run_from_the_rule(tmp_path, capsys):
    # the run's first batch is the cloned rule's: it switches where the untrained actor
    # (probability 0.01 a decision) hardly does, so its productivity differs from the
    # untrained run's
    base = SMALL + ["--total-iters", "1", "--critic-warmup", "1"]
    plain = train(parse_args(base + ["--out", str(tmp_path / "plain")]))
    cloned = train(parse_args(base + ["--imitate", repr(SPEC), "--imitate-epochs", "3",
                                      "--out", str(tmp_path / "cloned")]))
    assert "imitate_cross_entropy" in capsys.readouterr().out
    assert cloned[0]["productivity"] != plain[0]["productivity"]
    saved = torch.load(tmp_path / "cloned" / "policy.pt", weights_only=True)
    assert saved["args"]["imitate"] == repr(SPEC)


@pytest.mark.parametrize("extra, message", [
    (["--imitate", "regime"], "--imitate 'regime': must be the literal of a dict"),
    (["--imitate", "{'pools': {}, 'crossover': 0.8}"], "pools=.*must be a non-empty mapping"),
    (["--imitate", "{'pools': {1.0: (1.0, 0.1)}, 'crossover': 0.8}"],
     r"pools\[1.0\]=.*must be \(switch_rate, dr_below, pl_below\)"),
    (["--imitate", "{'pools': {1.0: (1.0, 0.1, 0.1)}, 'crossover': -1}"],
     "crossover=-1 out of range"),
    (["--imitate", "{'pools': {1.0: (1.0, 0.1, 0.1)}, 'crossover': 1, 'estimate': 'memo'}"],
     "estimate='memo': must be one of"),
    (["--imitate", "{'pools': {1.0: (1.0, 0.1, 0.1)}, 'crossover': 1, 'window': True}"],
     "must be the literal of a dict with the keys"),
    (["--critic-warmup", "-1"], "--critic-warmup must be >= 0"),
    (["--imitate-epochs", "0"], "--imitate-epochs must be >= 1"),
])
def test_bad_imitation_arguments_are_refused(extra, message, capsys):
    with pytest.raises(SystemExit):
        train_main(SMALL + extra)
    assert __import__("re").search(message, capsys.readouterr().err)


def test_imitate_needs_the_columns_the_rule_reads(capsys):
    with pytest.raises(SystemExit):
        train_main(["--set", "N=10", "--imitate", repr(SPEC)])
    assert "--imitate: RegimeSwitching reads ['rate_corrective', 'rate_all_memory']" in (
        capsys.readouterr().err)
    # the window's rule reads the paper's columns, which every config has
    assert parse_args(["--set", "N=10", "--imitate", repr(WINDOW)]).imitate == repr(WINDOW)
