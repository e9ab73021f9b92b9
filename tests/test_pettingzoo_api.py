"""PettingZoo's own API tests, and the parts of the env card they do not check."""

from __future__ import annotations

import contextlib
import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.test.state_test import test_state as pz_state_test
from pettingzoo.test.state_test import test_state_space as pz_state_space_test

from conftest import random_policy, record_episode
from sacrifice_env import AgentState
from sacrifice_env.sacrifice_v0 import env as aec_env
from sacrifice_env.sacrifice_v0 import parallel_env

# Short episodes of every flavour the env card documents.
CONFIGS = {
    "paper_abm": dict(preset="paper_abm", T=2.0),
    "meanfield": dict(preset="meanfield", T=50.0),
    "initial_pl": dict(preset="paper_abm", T=2.0, N=6, initial_pl=2),
    "initial_pl_indices": dict(preset="meanfield", T=25.0, N=5, initial_pl=[1, 3]),
    "individual": dict(preset="meanfield", T=25.0, reward="individual"),
    "two_robots": dict(preset="paper_abm", T=2.0, N=2),
    "per_agent_dp0": dict(preset="paper_abm", T=2.0, N=3, dp0=[1.0, 1.3, 1.5]),
    # the reset distributions of the training envs
    "random_start": dict(preset="paper_abm", T=2.0, initial_state="random"),
    "random_r_int": dict(preset="meanfield", T=25.0, initial_state="random",
                         r_int_range=(0.01, 100.0)),
    # changing interaction regimes (issue #14)
    "r_int_schedule": dict(preset="meanfield", T=50.0, r_int_schedule=((0, 0.3), (20.0, 10.0))),
    "r_int_schedule_periodic": dict(preset="paper_abm", T=2.0,
                                    r_int_schedule=((0, 2.0), (0.5, 0.0), (1.0, 40.0))),
    "noisy_fixes": dict(preset="paper_abm", T=2.0, fix_noise=0.3),
    "noisy_fixes_spatial": dict(preset="cylinder10", T=5.0, fix_noise=0.2),
    "estimated": dict(preset="meanfield", T=50.0, estimate_bias=0.5, estimate_noise=0.2),
    # failures: agents terminated and removed mid-episode, at a rate and at set times
    "failures": dict(preset="paper_abm", T=2.0, failure_rate=1.0),
    "failures_scheduled": dict(preset="meanfield", T=25.0, initial_pl=3,
                               failures=((2.0, 0), (5.0, 7), (5.0, 8), (20.0, 29))),
    "failures_dict": dict(preset="paper_abm", T=2.0, failure_rate=2.0, dict_observations=True),
    # heterogeneous robots: two more observation columns
    "heterogeneous": dict(preset="paper_abm", T=2.0, N=4, r_L_factor=(0.5, 1.0, 2.0, 4.0),
                          tau_p_factor=(2.0, 1.0, 0.5, 0.25)),
    "heterogeneous_meanfield": dict(preset="meanfield", T=50.0, N=6, pl_dagger="exponential",
                                    r_L_factor=(0.5, 2.0) * 3, dict_observations=True),
    # the conventions of third-party trainers: the mask in a dict observation, the episode
    # length as PettingZoo's max_cycles
    "dict_observations": dict(preset="meanfield", N=6, T=50.0, initial_pl=2, tau_p=5.0,
                              dict_observations=True),
    "max_cycles": dict(preset="paper_abm", max_cycles=100),
}


@contextlib.contextmanager
def warnings_as_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the spaces' bounds are finite: no infinity warning
        # the API tests call reset(options={"options": 1}); the env reads no options and
        # says so (tests/test_bad_input.py checks the warning)
        warnings.filterwarnings("ignore", message=r".*reset options \['options'\] are not read")
        yield


@pytest.mark.parametrize("name", CONFIGS)
def test_parallel_api(name):
    with warnings_as_errors():
        parallel_api_test(parallel_env(**CONFIGS[name]), num_cycles=10_000)


@pytest.mark.parametrize("name", ["paper_abm", "meanfield", "initial_pl", "individual",
                                  "random_r_int", "dict_observations", "failures",
                                  "failures_scheduled", "heterogeneous"])
def test_aec_api(name):
    with warnings_as_errors():
        api_test(aec_env(**CONFIGS[name]), num_cycles=300)


@pytest.mark.parametrize("name", ["paper_abm", "meanfield", "initial_pl"])
def test_state_api(name):
    with warnings_as_errors():
        env = aec_env(**CONFIGS[name])
        pz_state_space_test(env)
        pz_state_test(env, num_cycles=300)


def test_state_in_state_space_at_every_step_of_an_episode():
    env = parallel_env(preset="meanfield", T=100.0, N=6, initial_pl=2)
    frames = record_episode(env, seed=3, policy=random_policy(0, p_switch=0.05))
    assert len(frames) == env.config.n_steps + 1
    for t, frame in enumerate(frames):
        state = frame[-1]
        assert state.dtype == np.float32
        assert env.state_space.contains(state), f"state() outside state_space at step {t}"


def test_spaces_are_the_same_object_every_call():
    env = parallel_env(N=3, T=2.0)
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
    env.reset(seed=0)
    env.step(dict.fromkeys(env.agents, 0))
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_spaces[agent]
        assert env.action_space(agent) is env.action_spaces[agent]


def test_metadata():
    meta = parallel_env(N=2, T=2.0).metadata
    assert meta["name"] == "sacrifice_v0"
    assert "ansi" in meta["render_modes"]
    assert meta["is_parallelizable"] is True
    assert meta["render_fps"] > 0


def test_agent_names():
    env = parallel_env(N=4, T=2.0)
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2", "robot_3"]


@pytest.mark.parametrize("kind", ["parallel", "aec"])
def test_pettingzoo_make(kind):
    env = pettingzoo.make(kind, "sacrifice/sacrifice_v0", preset="meanfield", N=3, T=5.0)
    assert env.unwrapped.config.N == 3 and env.unwrapped.config.T == 5.0
    env.reset(seed=0)
    if kind == "parallel":
        assert isinstance(env, pettingzoo.ParallelEnv)
        env.step(dict.fromkeys(env.agents, 0))
    else:
        assert isinstance(env, pettingzoo.AECEnv)
        env.step(0)


def test_ansi_render_is_one_line_per_step():
    env = parallel_env(preset="meanfield", N=5, T=10.0, initial_pl=1, render_mode="ansi")
    env.reset(seed=0)
    lines = [env.render()]
    policy = random_policy(1, p_switch=0.1)
    while env.agents:
        env.step(policy(0, dict.fromkeys(env.agents), None))
        lines.append(env.render())
    for line in lines:
        assert isinstance(line, str) and line and "\n" not in line
    # the line changes with the state: the step counter alone makes consecutive lines differ
    assert len(set(lines)) == len(lines)


def _info_value_ok(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@pytest.mark.parametrize("name", ["paper_abm", "meanfield", "individual"])
def test_infos_same_numeric_keys_at_reset_and_every_step(name):
    env = parallel_env(**CONFIGS[name])
    frames = record_episode(env, seed=0, policy=random_policy(2, p_switch=0.1))
    reset_infos = frames[0][4]
    keys = set(reset_infos[env.possible_agents[0]])
    assert keys == {"state", "gamma", "productivity"}
    for t, frame in enumerate(frames):
        infos = frame[4]
        assert set(infos) == set(env.possible_agents)
        for agent, info in infos.items():
            assert set(info) == keys, f"step {t}, {agent}: keys {set(info)} != {keys}"
            for key, value in info.items():
                assert _info_value_ok(value), f"step {t}, {agent}: {key}={value!r}"
            assert info["state"] in set(AgentState)


def test_action_mask_blocks_switching_exactly_in_pl_dagger():
    # long PL_dagger so that plenty of steps are spent in it
    env = parallel_env(preset="meanfield", N=6, T=100.0, tau_p=20.0, initial_pl=2,
                       dict_observations=True)
    frames = record_episode(env, seed=4, policy=random_policy(3, p_switch=0.2))
    seen = set()
    for frame in frames:
        for agent, info in frame[4].items():
            in_pd = info["state"] == AgentState.PL_dagger
            expected = [1, 0] if in_pd else [1, 1]
            assert frame[0][agent]["action_mask"].tolist() == expected
            seen.add(in_pd)
    assert seen == {True, False}, "the episode never visited PL_dagger; the test proves nothing"
