"""The conventions third-party trainers rely on: PettingZoo's ``max_cycles``, infos that
JSON can write, the action mask in a dict observation, finite observation bounds taken
from the config, ``group_map`` on the TorchRL env, and the PettingZoo registration."""

from __future__ import annotations

import json

import numpy as np
import pettingzoo
import pytest
import torch
from pettingzoo.test import max_cycles_test

from conftest import random_policy, record_episode
from sacrifice_env import AgentState, Simulator, make_config, sacrifice_v0
from sacrifice_env.torchrl_env import SacrificeEnv


def test_pettingzoos_max_cycles_test():
    max_cycles_test(sacrifice_v0)


@pytest.mark.parametrize("preset", ["meanfield", "paper_abm", "cylinder10"])
def test_max_cycles_is_the_number_of_steps_in_an_episode(preset):
    cfg = make_config(preset, max_cycles=7)
    assert cfg.n_steps == 7 and cfg.T == pytest.approx(7 * cfg.dt)
    if not cfg.spatial:  # (the spatial presets' dt is their trajectories' step)
        assert make_config(preset, max_cycles=7, dt=0.01).n_steps == 7  # another dt
    env = SacrificeEnv(batch_size=2, preset=preset, max_cycles=3)
    td = env.reset()
    for step in range(3):
        td = env.step(td.set(("agents", "action"), torch.zeros(2, cfg.N, dtype=torch.int64)))
        assert bool(td["next", "truncated"].all()) == (step == 2)
        td = td["next"]


@pytest.mark.parametrize("value", [0, -3, 1.5, True, "4", 2**24 + 1])
def test_bad_max_cycles_is_refused_with_its_range(value):
    with pytest.raises(ValueError, match=r"max_cycles=.* out of range: must be an int in \[1, "):
        make_config("meanfield", max_cycles=value)


def test_max_cycles_and_t_together_are_refused():
    with pytest.raises(ValueError, match="give max_cycles or T, not both"):
        sacrifice_v0.parallel_env(max_cycles=4, T=1.0)


@pytest.mark.parametrize("dict_observations", [False, True])
def test_infos_are_json(dict_observations):
    env = sacrifice_v0.parallel_env(preset="meanfield", N=6, T=60.0, tau_p=10.0, initial_pl=2,
                                    dict_observations=dict_observations)
    frames = record_episode(env, seed=1, policy=random_policy(0, p_switch=0.2))
    codes = set()
    for frame in frames:
        infos = frame[4]
        assert json.loads(json.dumps(infos)) == infos  # plain numbers, a round trip
        codes |= {info["state"] for info in infos.values()}
    assert AgentState.PL_dagger in codes, "no PL_dagger robot was seen"


def test_dict_observations_carry_the_mask_where_pettingzoos_masked_envs_do():
    env = sacrifice_v0.parallel_env(preset="meanfield", N=6, T=60.0, tau_p=10.0, initial_pl=2,
                                    dict_observations=True)
    plain = sacrifice_v0.parallel_env(preset="meanfield", N=6, T=60.0, tau_p=10.0, initial_pl=2)
    space = env.observation_space("robot_0")
    assert set(space.spaces) == {"observation", "action_mask"}
    assert space["observation"] == plain.observation_space("robot_0")
    a = record_episode(env, seed=1, policy=random_policy(0, p_switch=0.2))
    b = record_episode(plain, seed=1, policy=random_policy(0, p_switch=0.2))
    assert len(a) == len(b)
    for fa, fb in zip(a, b):
        for agent, obs in fa[0].items():
            assert space.contains(obs)
            assert obs["action_mask"].dtype == np.int8
            # the same vector as the plain env's, and the mask its infos would have held
            np.testing.assert_array_equal(obs["observation"], fb[0][agent])
            pd = fb[4][agent]["state"] == AgentState.PL_dagger
            assert obs["action_mask"].tolist() == ([1, 0] if pd else [1, 1])
            assert fa[4][agent] == fb[4][agent]
        assert fa[1] == fb[1]


def test_dict_observations_must_be_a_bool():
    with pytest.raises(ValueError, match="dict_observations=1: must be True or False"):
        sacrifice_v0.parallel_env(dict_observations=1)


@pytest.mark.parametrize("preset", ["meanfield", "paper_abm", "cylinder10", "formation3"])
def test_observation_and_state_bounds_are_finite(preset):
    env = sacrifice_v0.parallel_env(preset=preset)
    for space in (env.observation_space("robot_0"), env.state_space):
        assert np.isfinite(space.high).all() and (space.low == 0).all()
    high = env.observation_space("robot_0").high
    rate = high[6:8]
    assert (rate >= env.sim.rate_high).all() and (rate <= env.sim.rate_high * (1 + 1e-6)).all()
    torchrl = SacrificeEnv(batch_size=1, preset=preset)
    assert torch.equal(torchrl.observation_spec["agents", "observation"].space.high[0, 0],
                       torch.from_numpy(high))


def test_the_rate_bound_is_reached_by_a_robot_in_every_event_of_every_step():
    # two robots and 3 periodic events a step: both robots are in every event, so from the
    # first step on their rates are the bound itself, and stay inside the space
    fields = dict(preset="paper_abm", N=2, dt=0.02, r_int=3 / 0.02, T=1.0)
    env = sacrifice_v0.parallel_env(**fields)
    assert env.sim.rate_high == pytest.approx(3 / 0.02)
    frames = record_episode(env, seed=0, policy=lambda t, obs, infos: dict.fromkeys(obs, 0))
    rates = np.array([[o[6] for o in frame[0].values()] for frame in frames[1:]])
    np.testing.assert_allclose(rates, 3 / 0.02, rtol=1e-6)
    space = env.observation_space("robot_0")
    assert all(space.contains(o) for frame in frames for o in frame[0].values())
    # Poisson events have no such cap but the window counter's: 127 a step (int8)
    assert Simulator(make_config("meanfield")).rate_high == pytest.approx(127 / 0.25)


def test_the_torchrl_env_has_the_group_map_of_torchrls_multi_agent_envs():
    env = SacrificeEnv(batch_size=3, preset="meanfield", N=4)
    assert env.group_map == {"agents": ["robot_0", "robot_1", "robot_2", "robot_3"]}
    # every group names a sub-tensordict of the specs, with one entry per agent
    for group, agents in env.group_map.items():
        assert env.observation_spec[group].shape == (3, len(agents))
        assert env.full_action_spec[group, "action"].shape == (3, len(agents))
    assert env.group_map["agents"] == sacrifice_v0.parallel_env(N=4).possible_agents


def test_torchrls_pettingzoo_wrapper_reads_the_mask_from_the_dict_observation():
    from torchrl.envs import PettingZooWrapper

    env = PettingZooWrapper(sacrifice_v0.parallel_env(
        preset="meanfield", N=4, T=40.0, tau_p=10.0, initial_pl=1, dict_observations=True),
        use_mask=True)
    td = env.reset(seed=0)
    actions = torch.zeros(4, dtype=torch.int64)
    actions[0] = 1  # robot_0 (a PL) becomes a DR; robot_1 (a DR) ...
    actions[1] = 1  # ... enters PL_dagger, where switching is masked
    td = env.step(td.set(("robot", "action"), actions))["next"]
    mask = td["robot", "action_mask"]
    assert mask.dtype == torch.bool and mask.tolist()[1] == [True, False]
    assert mask.tolist()[0] == [True, True]


def test_import_registers_the_env_with_pettingzoo():
    assert "sacrifice/sacrifice-v0" in pettingzoo.parallel_registry
    env = pettingzoo.make("parallel", "sacrifice/sacrifice_v0", max_cycles=2)
    env.reset(seed=0)
    env.step(dict.fromkeys(env.agents, 0))
    _, _, _, truncations, _ = env.step(dict.fromkeys(env.agents, 0))
    assert all(truncations.values()) and not env.agents
