"""The native TorchRL env and TorchRL's own PettingZoo wrapper around sacrifice_v0."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import MarlGroupMapType, check_env_specs

from sacrifice_env import Simulator, make_config, sacrifice_v0
from sacrifice_env.torchrl_env import SacrificeEnv


@pytest.mark.parametrize("preset, B, kw", [
    ("meanfield", 1, dict(T=5.0)),
    ("meanfield", 5, dict(T=5.0, initial_pl=4)),
    ("paper_abm", 3, dict(T=0.5, N=7, reward="individual")),
])
def test_native_env_passes_check_env_specs(preset, B, kw):
    check_env_specs(SacrificeEnv(batch_size=B, preset=preset, **kw), seed=0)


@pytest.mark.parametrize("kw", [dict(preset="meanfield", T=5.0, N=5), dict(preset="paper_abm", T=0.3)])
def test_pettingzoo_wrapper_passes_check_env_specs(kw):
    env = PettingZooWrapper(sacrifice_v0.parallel_env(**kw),
                            group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, return_state=True)
    check_env_specs(env, seed=0)


def _actions(B, N, steps, seed):
    g = torch.Generator().manual_seed(seed)
    return [(torch.rand((B, N), generator=g) < 0.1).long() for _ in range(steps)]


def test_torchrl_env_equals_the_core_it_wraps():
    cfg = make_config("meanfield", T=20.0, initial_pl=5)
    B, steps = 4, cfg.n_steps
    env = SacrificeEnv(batch_size=B, config=cfg)
    env.set_seed(11)
    td = env.reset()
    sim = Simulator(cfg)
    state = sim.init(B)
    gen = torch.Generator().manual_seed(11)
    assert torch.equal(td["agents", "observation"], sim.observe(state))
    for action in _actions(B, cfg.N, steps, 0):
        td["agents", "action"] = action
        nxt = env.step(td)["next"]
        result = sim.step(state, action.bool(), gen)
        assert torch.equal(nxt["agents", "observation"], sim.observe(state))
        assert torch.equal(nxt["state"], sim.global_state(state))
        assert torch.equal(nxt["agents", "reward"][..., 0], result.reward.float())
        assert torch.equal(nxt["truncated"][:, 0], result.truncated)
        td = nxt
    assert bool(td["done"].all()) and not bool(td["terminated"].any())


def test_done_flags_at_both_levels_truncate_exactly_at_T():
    env = SacrificeEnv(batch_size=2, preset="paper_abm", T=0.2, N=4)
    td = env.reset()
    n = env.config.n_steps
    for k in range(n):
        td["agents", "action"] = torch.zeros((2, 4), dtype=torch.long)
        td = env.step(td)["next"]
        last = k == n - 1
        for key in ("done", "truncated"):
            assert bool(td[key].all()) == last and bool(td[key].any()) == last
            assert torch.equal(td["agents", key], td[key].unsqueeze(1).expand(2, 4, 1))
        assert not td["terminated"].any() and not td["agents", "terminated"].any()


def test_partial_reset_resets_only_the_marked_swarms():
    env = SacrificeEnv(batch_size=3, preset="meanfield", T=50.0, initial_pl=3)
    env.set_seed(0)
    td = env.reset()
    for action in _actions(3, 30, 40, 1):
        td["agents", "action"] = action
        td = env.step(td)["next"]
    before = env._swarms.clone()
    # as a collector does: the current data with "_reset" marking the swarms to restart
    out = env.reset(td.clone().set("_reset", torch.tensor([[True], [False], [True]])))
    assert env._swarms.t.tolist() == [0, 40, 0]
    assert torch.equal(env._swarms.err[1], before.err[1])
    assert torch.equal(out["agents", "observation"][1], td["agents", "observation"][1])
    fresh = SacrificeEnv(batch_size=1, preset="meanfield", T=50.0, initial_pl=3).reset()
    assert torch.equal(out["agents", "observation"][0], fresh["agents", "observation"][0])


def test_same_seed_same_rollout_and_a_different_seed_differs():
    def rollout(seed):
        env = SacrificeEnv(batch_size=2, preset="meanfield", T=30.0)
        env.set_seed(seed)
        torch.manual_seed(123)  # the random policy of rollout(); the env has its own generator
        return env.rollout(60, break_when_any_done=False)

    a, b, c = rollout(5), rollout(5), rollout(6)
    assert (a == b).all()
    assert not torch.equal(a["next", "agents", "observation"], c["next", "agents", "observation"])


def test_bad_batch_size_and_mixed_config_arguments():
    with pytest.raises(ValueError, match="batch_size"):
        SacrificeEnv(batch_size=0)
    with pytest.raises(ValueError, match="not both"):
        SacrificeEnv(config=make_config("meanfield"), r_int=2.0)


@pytest.mark.parametrize("k", [3, 7])
def test_decision_steps_act_once_then_keep_and_sum_the_rewards(k):
    # T = 10 steps: with k = 3 the last env step is one core step, with k = 7 three
    cfg = make_config("meanfield", T=2.5, initial_pl=5)
    B = 4
    env = SacrificeEnv(batch_size=B, config=cfg, decision_steps=k)
    check_env_specs(env, seed=0)
    env.set_seed(2)
    td = env.reset()
    sim = Simulator(cfg)
    state = sim.init(B)
    gen = torch.Generator().manual_seed(2)
    total = torch.zeros(B, cfg.N, dtype=torch.float64)
    keep = torch.zeros(B, cfg.N, dtype=torch.bool)
    for action in _actions(B, cfg.N, -(-cfg.n_steps // k), 4):
        td["agents", "action"] = action
        nxt = env.step(td)["next"]
        reward = torch.zeros(B, cfg.N, dtype=torch.float64)
        for j in range(k):
            result = sim.step(state, action.bool() if j == 0 else keep, gen)
            reward += result.reward
            if bool(result.truncated.all()):
                break
        total += reward
        assert torch.equal(nxt["agents", "observation"], sim.observe(state))
        assert torch.allclose(nxt["agents", "reward"][..., 0].double(), reward, atol=1e-7)
        td = nxt
    assert bool(td["done"].all())
    # the return is still <Pi/N>
    assert torch.allclose(total[:, 0], sim.productivity(state).mean(1), atol=1e-12)


def test_bad_decision_steps():
    with pytest.raises(ValueError, match="decision_steps=0 out of range"):
        SacrificeEnv(batch_size=1, preset="meanfield", decision_steps=0)


def test_decision_steps_stop_each_swarm_at_its_own_end():
    # swarm 1 restarts 2 core steps later than swarm 0, so it reaches T inside an env step
    cfg = make_config("meanfield", T=2.5, initial_pl=5)
    env = SacrificeEnv(batch_size=2, config=cfg, decision_steps=4)
    env.set_seed(0)
    td = env.reset()
    env.sim.step(env._swarms, torch.zeros(2, cfg.N, dtype=torch.bool), env._generator)
    env.sim.step(env._swarms, torch.zeros(2, cfg.N, dtype=torch.bool), env._generator)
    env.sim.reset(env._swarms, torch.tensor([False, True]))
    td = env._reset(td.set("_reset", torch.tensor([[False], [False]])))
    done_at = [None, None]
    for k in range(3):
        td["agents", "action"] = torch.zeros(2, cfg.N, dtype=torch.long)
        td = env.step(td)["next"]
        for b in range(2):
            if done_at[b] is None and bool(td["done"][b]):
                done_at[b] = k
                assert int(env._swarms.t[b]) == cfg.n_steps  # stopped exactly at T
                assert (td["agents", "observation"][b, :, -1] == 1.0).all()
    # swarm 0 (t = 2, 6, 10) ends with its second env step; swarm 1 (t = 0, 4, 8) inside
    # its third, after two of the four core steps
    assert done_at == [1, 2]


def _paired(B, seed, **kw):
    """Two envs on one seed, one with reward_scale="optimum", reset."""
    plain = SacrificeEnv(batch_size=B, preset="meanfield", **kw)
    scaled = SacrificeEnv(batch_size=B, preset="meanfield", reward_scale="optimum", **kw)
    for env in (plain, scaled):
        env.set_seed(seed)
    return plain, scaled, plain.reset(), scaled.reset()


def test_reward_scale_optimum_turns_each_swarms_reward_into_its_fraction_of_the_optimum():
    from sacrifice_env.analytic import analytic_optimum

    plain, scaled, a, b = _paired(6, 3, T=20.0, r_int_range=(0.01, 100.0))
    assert torch.equal(a["agents", "observation"], b["agents", "observation"])  # draws nothing
    r_int = scaled._swarms.r_int
    assert torch.equal(r_int, plain._swarms.r_int) and len(set(r_int.tolist())) == 6
    cfg = scaled.config
    optimum = torch.as_tensor(analytic_optimum(cfg.N, cfg.r_L, r_int.numpy(), cfg.tau_p)
                              .productivity, dtype=torch.float32).view(-1, 1, 1)
    total = 0.0
    for action in _actions(6, 30, 20, 2):
        a["agents", "action"], b["agents", "action"] = action, action.clone()
        a, b = plain.step(a)["next"], scaled.step(b)["next"]
        torch.testing.assert_close(b["agents", "reward"], a["agents", "reward"] / optimum,
                                   rtol=1e-6, atol=0.0)
        total += float(a["agents", "reward"].sum())
    assert total > 0  # the comparison saw rewards


def test_reward_scale_optimum_below_the_crossover_is_a_factor_five():
    # r_int = 0.3 on meanfield: the optimum is individual switching, eq. 6,
    # 1 / (1 + r_L tau_p) = 1 / (1 + 0.04 * 100) = 0.2
    plain, scaled, a, b = _paired(2, 0, T=20.0, r_int=0.3, initial_pl=4)
    assert scaled.config.r_L * scaled.config.tau_p == pytest.approx(4.0)
    for action in _actions(2, 30, 5, 1):
        a["agents", "action"], b["agents", "action"] = action, action.clone()
        a, b = plain.step(a)["next"], scaled.step(b)["next"]
        torch.testing.assert_close(b["agents", "reward"], 5 * a["agents", "reward"], rtol=1e-6,
                                   atol=0.0)
        assert float(a["agents", "reward"].sum()) > 0


def test_reward_scale_follows_a_partial_reset():
    from sacrifice_env.analytic import analytic_optimum

    _, env, _, td = _paired(3, 1, T=20.0, r_int_range=(0.01, 100.0))
    before, rates = env._scale.clone(), env._swarms.r_int.clone()
    env.reset(td.clone().set("_reset", torch.tensor([[False], [True], [False]])))
    assert env._swarms.r_int[1] != rates[1]  # a new draw
    cfg = env.config
    assert env._scale[1].item() == pytest.approx(
        1 / float(analytic_optimum(cfg.N, cfg.r_L, env._swarms.r_int[1].item(), cfg.tau_p)
                  .productivity), rel=1e-6)
    assert env._scale[0] == before[0] and env._scale[2] == before[2]


@pytest.mark.parametrize("kw, message", [
    (dict(preset="meanfield", reward_scale="fraction"), "reward_scale='fraction' unknown"),
    (dict(preset="cylinder10", reward_scale="optimum"), "well-mixed config"),
    (dict(preset="meanfield", T=50.0, r_int_schedule=((0, 0.3), (20.0, 10.0)),
          reward_scale="optimum"), "no r_int_schedule"),
])
def test_bad_reward_scale(kw, message):
    with pytest.raises(ValueError, match=message):
        SacrificeEnv(batch_size=2, **kw)
