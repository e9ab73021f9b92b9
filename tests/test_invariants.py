"""Invariants over random valid configs and random actions (hypothesis).

Everything is read through the PettingZoo env's public outputs (observations, rewards,
infos, state()), step by step over a whole (short) episode.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import random_policy, record_episode
from sacrifice_env import OBS_FIELDS, AgentState, Simulator
from sacrifice_env.sacrifice_v0 import parallel_env

NL, LOST, PD, PL = (int(s) for s in AgentState)
OBS = {name: i for i, name in enumerate(OBS_FIELDS)}
# tau_p as a multiple of dt: below one step, whole numbers of steps, and in between
TAU_P_IN_STEPS = {0.3: 1, 1.0: 1, 2.0: 2, 2.5: 3, 7.0: 7}

SETTINGS = settings(max_examples=35, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def env_kwargs(draw):
    N = draw(st.integers(2, 6))
    dt = draw(st.sampled_from([0.1, 0.25, 0.5, 1.0]))
    q = draw(st.sampled_from(sorted(TAU_P_IN_STEPS)))
    kw = dict(
        preset=None,
        N=N,
        dt=dt,
        T=draw(st.integers(1, 60)) * dt,
        gamma_thresh=draw(st.floats(0.05, 0.95)),
        dp0=draw(st.one_of(st.floats(0.1, 3.0),
                           st.lists(st.floats(0.1, 3.0), min_size=N, max_size=N))),
        loss=draw(st.sampled_from(["deterministic", "poisson"])),
        r_L=draw(st.floats(0.05, 5.0)),
        interactions=draw(st.sampled_from(["periodic", "poisson"])),
        r_int=draw(st.one_of(st.just(0.0), st.floats(0.1, 30.0))),
        collaboration=draw(st.sampled_from(["basic", "smart"])),
        tau_p=q * dt,
        pl_dagger=draw(st.sampled_from(["deterministic", "exponential"])),
        tau_window=draw(st.one_of(st.none(), st.floats(dt, 6 * dt))),
        initial_pl=draw(st.one_of(
            st.integers(0, N),
            st.lists(st.integers(0, N - 1), unique=True, max_size=N),
        )),
        reward=draw(st.sampled_from(["team", "individual"])),
    )
    return kw, TAU_P_IN_STEPS[q]


def _check_step(env, obs, infos, state):
    N = env.config.N
    codes = []
    for agent in env.possible_agents:
        o, info = obs[agent], infos[agent]
        assert env.observation_space(agent).contains(o), (agent, o)
        code = info["state"]
        assert code in (NL, LOST, PD, PL)
        codes.append(code)
        gamma = info["gamma"]
        assert math.isfinite(gamma)
        assert 0.0 <= gamma < 1.0
        assert gamma == o[OBS["gamma"]]
        if code == PL:
            assert gamma == 0.0
        # the observation's flags agree with the state: exactly one mode, lost iff DR_Lost
        mode = o[[OBS["mode_DR"], OBS["mode_PL_dagger"], OBS["mode_PL"]]]
        assert mode.tolist() == [float(code in (NL, LOST)), float(code == PD), float(code == PL)]
        assert o[OBS["lost"]] == float(code == LOST)
        if code in (NL, LOST):
            # lost exactly when gamma is above the threshold (float32 gamma, so a margin)
            margin = 1e-6
            if gamma > env.config.gamma_thresh + margin:
                assert code == LOST
            if gamma < env.config.gamma_thresh - margin:
                assert code == NL
        assert 0.0 <= info["productivity"] <= 1.0
    assert env.state_space.contains(state)
    fractions = state[-4:]
    assert fractions.tolist() == pytest.approx([codes.count(c) / N for c in range(4)], abs=1e-6)
    assert sum(codes.count(c) for c in range(4)) == N
    return codes


@SETTINGS
@given(env_kwargs(), st.integers(0, 2**31 - 1), st.floats(0.0, 0.5))
def test_invariants_over_an_episode(case, seed, p_switch):
    kw, pd_steps = case
    env = parallel_env(**kw)
    cfg = env.config
    n = cfg.n_steps
    actions = []
    policy = random_policy(seed, p_switch)

    def logging_policy(t, obs, infos):
        a = policy(t, obs, infos)
        actions.append(a)
        return a

    frames = record_episode(env, seed, logging_policy)
    assert len(frames) == n + 1
    codes = [_check_step(env, f[0], f[4], f[5]) for f in frames]
    nl_steps = np.zeros(cfg.N, dtype=int)
    returns = np.zeros(cfg.N)
    entered_pd = {}
    for t in range(1, n + 1):
        obs, rewards, terms, truncs, infos, _ = frames[t]
        before, after = codes[t - 1], codes[t]
        assert set(rewards) == set(env.possible_agents)
        assert not any(terms.values())
        assert all(v == (t == n) for v in truncs.values())
        for i, agent in enumerate(env.possible_agents):
            r = rewards[agent]
            assert math.isfinite(r) and 0.0 <= r <= (1 + 1e-6) / n
            returns[i] += r
            nl_steps[i] += after[i] == NL
            # productivity so far, recomputed from the states seen
            assert infos[agent]["productivity"] == pytest.approx(nl_steps[i] / n, abs=1e-12)
            switch = actions[t - 1][agent] == 1
            # the mode changes only through a switch, or from PL_dagger to PL
            if before[i] in (NL, LOST) and switch:
                assert after[i] in (PD, PL)
                entered_pd[i] = t
                if after[i] == PD:
                    # its gamma is frozen at the value it had when it switched
                    assert infos[agent]["gamma"] == frames[t - 1][4][agent]["gamma"]
            elif before[i] in (NL, LOST):
                assert after[i] in (NL, LOST)
            elif before[i] == PD:
                assert after[i] in (PD, PL)
                if after[i] == PD:
                    assert infos[agent]["gamma"] == frames[t - 1][4][agent]["gamma"]
            elif before[i] == PL:
                assert after[i] in ((NL, LOST) if switch else (PL,))
            # deterministic PL_dagger: a switch at step s makes the robot PL at s + n - 1
            if cfg.pl_dagger == "deterministic" and i in entered_pd:
                s = entered_pd[i]
                if t < s + pd_steps - 1:
                    assert after[i] == PD, (agent, s, t)
                elif t == s + pd_steps - 1:
                    assert after[i] == PL, (agent, s, t)
                    del entered_pd[i]
        if cfg.reward == "team":
            assert len(set(rewards.values())) == 1
    # the undiscounted return is the paper's <Pi/N>, the time average of the NL fraction;
    # float64 rewards: the return is <Pi/N> up to rounding in the sum
    pi = float(np.mean([c.count(NL) / cfg.N for c in codes[1:]]))
    team_return = returns.mean() if cfg.reward == "individual" else returns[0]
    assert team_return == pytest.approx(pi, rel=1e-12, abs=1e-12)
    if cfg.reward == "individual":
        assert returns == pytest.approx(nl_steps / n, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(
    "kw",
    [dict(preset="meanfield", T=50.0), dict(preset="paper_abm", T=2.0, N=7),
     dict(preset="meanfield", T=50.0, N=3, reward="individual")],
)
def test_episode_return_equals_productivity_to_1e9(kw):
    env = parallel_env(**kw)
    frames = record_episode(env, 1, random_policy(0, 0.02))
    agents = env.possible_agents
    pi = np.mean([np.mean([f[4][a]["state"] == NL for a in agents]) for f in frames[1:]])
    returns = [sum(f[1][a] for f in frames[1:]) for a in agents]
    assert abs(np.mean(returns) - pi) <= 1e-9


@SETTINGS
@given(env_kwargs(), st.integers(0, 2**31 - 1), st.integers(2, 5))
def test_batched_core_invariants(case, seed, B):
    kw, _ = case
    kw = dict(kw)
    env = parallel_env(**kw)  # only to build and validate the config
    sim = Simulator(env.config)
    state = sim.init(B)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(env.config.n_steps):
        result = sim.step(state, torch.rand((B, env.config.N), generator=gen) < 0.2, gen)
        code = sim.agent_state(state)
        gamma = sim.gamma(state)
        obs = sim.observe(state)
        assert bool(torch.isfinite(obs).all()) and bool(torch.isfinite(result.reward).all())
        assert bool(((gamma >= 0) & (gamma <= 1)).all())
        assert bool((gamma[code == PL] == 0).all())
        assert bool(((code >= 0) & (code <= 3)).all())
        counts = torch.nn.functional.one_hot(code, 4).sum(dim=1)
        assert bool((counts.sum(dim=1) == env.config.N).all())
        assert bool(((result.reward >= 0) & (result.reward <= 1)).all())
        prod = sim.productivity(state)
        assert bool(((prod >= 0) & (prod <= 1)).all())
        # rates are counts over a positive time: finite and non-negative, effective <= all
        rates = obs[..., [OBS["rate_all"], OBS["rate_effective"]]]
        assert bool((rates >= 0).all()) and bool((rates[..., 1] <= rates[..., 0]).all())
