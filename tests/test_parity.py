"""Parity between the copies of the dynamics: the batched core against single-swarm runs,
and the PettingZoo env against the core it wraps (STYLE: no second copy without a test)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import assert_same_state, random_policy, snapshot
from sacrifice_env import Simulator, make_config
from sacrifice_env.sacrifice_v0 import parallel_env

CORE_CONFIGS = {
    "periodic_deterministic_smart": dict(
        preset="paper_abm", N=6, dt=0.1, T=40.0, tau_L=1.0, r_int=5.0, tau_p=1.0,
        tau_window=0.5, initial_pl=1,
    ),
    "poisson_exponential_basic": dict(
        preset="meanfield", N=6, dt=0.25, T=100.0, r_L=0.3, r_int=3.0, tau_p=2.0,
    ),
    "periodic_poisson_loss_exponential_smart": dict(
        preset=None, N=5, dt=0.2, T=80.0, loss="poisson", r_L=0.5, interactions="periodic",
        r_int=4.0, collaboration="smart", tau_p=1.5, pl_dagger="exponential",
        dp0=[1.0, 1.3, 1.5, 0.7, 2.0], initial_pl=[0, 3],
    ),
    "poisson_deterministic_loss_basic": dict(
        preset=None, N=4, dt=0.05, T=20.0, loss="deterministic", tau_L=0.5,
        interactions="poisson", r_int=8.0, collaboration="basic", tau_p=0.3,
        pl_dagger="deterministic", gamma_thresh=0.3, reward="individual",
    ),
}


def _config(name):
    kw = dict(CORE_CONFIGS[name])
    return make_config(kw.pop("preset"), **kw)


@pytest.mark.parametrize("name", CORE_CONFIGS)
def test_batched_core_equals_single_swarm_runs(name):
    cfg = _config(name)
    sim, B = Simulator(cfg), 5
    batch = sim.init(B)
    singles = [sim.init(1) for _ in range(B)]
    gen = torch.Generator().manual_seed(0)
    policy_gen = torch.Generator().manual_seed(1)
    for t in range(cfg.n_steps):
        switch = torch.rand((B, cfg.N), generator=policy_gen) < 0.05
        draws = sim.draw(batch, gen)
        result = sim.apply(batch, switch, draws)
        for b in range(B):
            one = sim.apply(singles[b], switch[b : b + 1], draws.select(slice(b, b + 1)))
            where = f"{name}, step {t + 1}, swarm {b}"
            assert_same_state(batch.select(slice(b, b + 1)), singles[b], where)
            assert torch.equal(result.reward[b : b + 1], one.reward), where
            assert torch.equal(result.truncated[b : b + 1], one.truncated), where
    assert bool(result.truncated.all())
    # what the robots see is a function of the state alone, so it agrees too
    for b in range(B):
        assert torch.equal(sim.observe(batch)[b : b + 1], sim.observe(singles[b]))
        assert torch.equal(sim.global_state(batch)[b : b + 1], sim.global_state(singles[b]))
    # the swarms really did differ from each other (the comparison was not trivial)
    assert len({tuple(batch.mode[b].tolist() + batch.age[b].tolist()) for b in range(B)}) > 1


ENV_CONFIGS = {
    "meanfield": dict(preset="meanfield", N=6, T=100.0, tau_p=10.0, initial_pl=2),
    "paper_abm": dict(preset="paper_abm", N=5, T=4.0, tau_p=0.5, initial_pl=[1]),
    "individual": dict(preset="meanfield", N=4, T=50.0, tau_p=5.0, reward="individual"),
}


@pytest.mark.parametrize("name", ENV_CONFIGS)
def test_pettingzoo_env_equals_core(name):
    seed = 21
    env = parallel_env(**ENV_CONFIGS[name])
    obs, infos = env.reset(seed=seed)
    # the env seeds its own torch.Generator with manual_seed(seed) at reset and steps
    # Simulator(env.config) with B = 1
    sim = Simulator(env.config)
    gen = torch.Generator().manual_seed(seed)
    state = sim.init(1)
    agents = env.possible_agents
    policy = random_policy(5, p_switch=0.1)

    def compare(obs, infos, rewards=None, result=None, where=""):
        core_obs = sim.observe(state)[0].numpy()
        codes = sim.agent_state(state)[0].tolist()
        for i, a in enumerate(agents):
            np.testing.assert_array_equal(obs[a], core_obs[i], err_msg=f"{where} {a}")
            assert infos[a]["state"] == codes[i], f"{where} {a}"
            assert infos[a]["productivity"] == float(sim.productivity(state)[0, i]), where
            if rewards is not None:
                assert rewards[a] == float(result.reward[0, i]), f"{where} {a}"
        np.testing.assert_array_equal(env.state(), sim.global_state(state)[0].numpy(), err_msg=where)

    compare(obs, infos, where="reset")
    t = 0
    while env.agents:
        actions = policy(t, obs, infos)
        obs, rewards, terms, truncs, infos = env.step(actions)
        switch = torch.tensor([[actions[a] for a in agents]], dtype=torch.bool)
        result = sim.step(state, switch, gen)
        t += 1
        compare(obs, infos, rewards, result, where=f"step {t}")
        assert all(truncs[a] == bool(result.truncated[0]) for a in agents)
        assert not any(terms.values())
    assert t == env.config.n_steps


def test_partial_reset_resets_only_masked_swarms():
    cfg = _config("poisson_exponential_basic")
    sim, B = Simulator(cfg), 4
    state = sim.init(B)
    gen = torch.Generator().manual_seed(3)
    for _ in range(60):
        sim.step(state, torch.rand((B, cfg.N), generator=gen) < 0.1, gen)
    before = snapshot(state)
    mask = torch.tensor([True, False, True, False])
    sim.reset(state, mask)
    fresh = sim.init(1)
    for b in range(B):
        if mask[b]:
            assert_same_state(state.select(slice(b, b + 1)), fresh, f"reset swarm {b}")
        else:
            kept = {k: v[b : b + 1] for k, v in before.items()}
            assert_same_state(snapshot(state.select(slice(b, b + 1))), kept, f"kept swarm {b}")
    # the kept swarms had moved away from a fresh state (the check above was not trivial)
    assert not torch.equal(before["t"][1:2], fresh.t)


def test_partial_reset_then_steps_leave_the_others_on_their_course():
    cfg = _config("periodic_deterministic_smart")
    sim, B = Simulator(cfg), 3
    gen = torch.Generator().manual_seed(8)
    a = sim.init(B)
    for _ in range(25):
        sim.step(a, torch.rand((B, cfg.N), generator=gen) < 0.1, gen)
    b = a.clone()
    mask = torch.tensor([False, True, False])
    sim.reset(b, mask)
    for _ in range(25):
        switch = torch.rand((B, cfg.N), generator=gen) < 0.1
        draws = sim.draw(a, gen)
        sim.apply(a, switch, draws)
        sim.apply(b, switch, draws)
    for k in (0, 2):
        assert_same_state(a.select(slice(k, k + 1)), b.select(slice(k, k + 1)), f"swarm {k}")
    assert int(b.t[1]) == 25 and int(a.t[1]) == 50


def test_partial_reset_with_per_swarm_initial_pl():
    cfg = _config("poisson_exponential_basic")
    sim = Simulator(cfg)
    state = sim.init(2)
    gen = torch.Generator().manual_seed(0)
    for _ in range(10):
        sim.step(state, torch.ones((2, cfg.N), dtype=torch.bool), gen)
    before = snapshot(state)
    initial = torch.zeros((2, cfg.N), dtype=torch.bool)
    initial[0, [1, 4]] = True
    initial[1, 0] = True  # ignored: swarm 1 is not reset
    sim.reset(state, torch.tensor([True, False]), initial_pl=initial)
    assert sim.agent_state(state)[0].tolist() == [0, 3, 0, 0, 3, 0]
    assert_same_state(
        snapshot(state.select(slice(1, 2))), {k: v[1:2] for k, v in before.items()}, "swarm 1"
    )
