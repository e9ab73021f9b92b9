"""Hypothesis over the edges (issue #12): configs near the ends of their ranges stay finite
and keep the invariants, and any sequence of calls on the parallel env, good and bad, leaves
it consistent, a rejected call changing nothing."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from conftest import snapshot
from sacrifice_env import AgentState
from sacrifice_env.config import DP0_RANGE, GAMMA_THRESH_RANGE, TAU_P_RANGE
from sacrifice_env.sacrifice_v0 import parallel_env


def near_edges(low: float, high: float):
    """Floats at, just inside and log-uniformly between the ends of [low, high]."""
    inside = st.floats(math.log10(low), math.log10(high)).map(lambda e: 10.0 ** e)
    return st.one_of(st.sampled_from([low, high, low * 1.5, high / 1.5]), inside).map(
        lambda v: min(max(v, low), high))


@st.composite
def edge_kwargs(draw):
    N = draw(st.integers(2, 5))
    dt = draw(st.sampled_from([0.01, 0.25, 1.0]))
    return dict(
        preset=draw(st.sampled_from(["meanfield", "paper_abm"])), N=N, dt=dt,
        T=draw(st.integers(1, 12)) * dt,
        dp0=draw(near_edges(*DP0_RANGE)),
        gamma_thresh=draw(st.one_of(st.sampled_from(GAMMA_THRESH_RANGE),
                                    st.floats(*GAMMA_THRESH_RANGE))),
        tau_p=draw(near_edges(*TAU_P_RANGE)),
        r_L=draw(near_edges(1e-9, 1e3)),
        r_int=draw(st.one_of(st.just(0.0), near_edges(1e-9, 100.0 / dt))),
        tau_window=draw(st.one_of(st.none(), near_edges(dt, 1e9))),
        initial_pl=draw(st.integers(0, N)),
    )


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kw=edge_kwargs(), actions=st.lists(st.integers(0, 2**20), min_size=12, max_size=12))
def test_edge_configs_stay_finite_and_keep_the_invariants(kw, actions):
    env = parallel_env(**kw)
    cfg = env.config
    obs, infos = env.reset(seed=0)
    total = 0.0
    for bits in actions:
        if not env.agents:
            break
        obs, rewards, _, _, infos = env.step({a: (bits >> i) & 1 for i, a in enumerate(env.agents)})
        values = np.stack(list(obs.values()))
        assert np.isfinite(values).all() and np.isfinite(env.state()).all()
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
        codes = [i["state"] for i in infos.values()]
        assert all(c in set(map(int, AgentState)) for c in codes)
        step_reward = next(iter(rewards.values()))
        # the team reward: the not-lost fraction times dt / T
        assert math.isclose(step_reward, codes.count(0) / cfg.N / cfg.n_steps, rel_tol=1e-5,
                            abs_tol=1e-12)
        total += step_reward
        assert all(0.0 <= i["productivity"] <= 1.0 for i in infos.values())
    assert -1e-6 <= total <= 1.0 + 1e-6


class ParallelEnvMachine(RuleBasedStateMachine):
    """Random calls of reset, step (good and bad actions), state and render."""

    @initialize(seed=st.integers(0, 2**32))
    def build(self, seed):
        self.env = parallel_env(preset="paper_abm", N=4, T=0.4, initial_pl=1,
                                render_mode="ansi")
        self.env.reset(seed=seed)
        self.started = True

    def _frozen(self):
        env = self.env
        return (snapshot(env._state), env._generator.get_state().clone(), env.state().copy(),
                list(env.agents))

    def _same(self, before):
        core, gen, state, agents = before
        now = snapshot(self.env._state)
        assert all(np.array_equal(now[k].numpy(), core[k].numpy()) for k in core)
        assert np.array_equal(self.env._generator.get_state().numpy(), gen.numpy())
        assert np.array_equal(self.env.state(), state) and self.env.agents == agents

    @rule(seed=st.one_of(st.none(), st.integers(0, 2**64 - 1)))
    def reset(self, seed):
        obs, infos = self.env.reset(seed=seed)
        assert set(obs) == set(infos) == set(self.env.agents)

    @rule(bits=st.integers(0, 15))
    def step(self, bits):
        if not self.env.agents:
            before = self._frozen()
            try:
                self.env.step({})
            except ValueError:
                self._same(before)
                return
            raise AssertionError("a step after the end was accepted")
        self.env.step({a: (bits >> i) & 1 for i, a in enumerate(self.env.agents)})

    @rule(bad=st.sampled_from([2, -1, 0.5, "1", None, True, [1]]), who=st.integers(0, 3))
    def bad_step(self, bad, who):
        if not self.env.agents:
            return
        actions = dict.fromkeys(self.env.agents, 0)
        actions[self.env.agents[who % len(self.env.agents)]] = bad
        before = self._frozen()
        try:
            self.env.step(actions)
        except ValueError:
            self._same(before)
            return
        raise AssertionError(f"action {bad!r} was accepted")

    @rule(seed=st.sampled_from([-1, 1.5, "3", True, 2**64]))
    def bad_reset(self, seed):
        before = self._frozen()
        try:
            self.env.reset(seed=seed)
        except ValueError:
            self._same(before)
            return
        raise AssertionError(f"seed {seed!r} was accepted")

    @rule()
    def look(self):
        state = self.env.state()
        state[:] = -1.0  # the caller's copy: the env must not see this
        assert isinstance(self.env.render(), str)

    @invariant()
    def consistent(self):
        if not getattr(self, "started", False):
            return
        state = self.env.state()
        assert np.isfinite(state).all() and (state >= 0).all()
        assert self.env.agents in ([], self.env.possible_agents)


TestParallelEnvMachine = ParallelEnvMachine.TestCase
TestParallelEnvMachine.settings = settings(max_examples=25, stateful_step_count=30,
                                           deadline=None,
                                           suppress_health_check=[HealthCheck.too_slow])
