"""Same seed and actions give the same whole episode; nothing else moves it.

PettingZoo's parallel seed test stops after one step, so this is our own, over every step
of an episode: observations, rewards, terminations, truncations, infos and state().
"""

from __future__ import annotations

import random

import numpy as np
import torch

from conftest import assert_same_frames, frames_equal, random_policy, record_episode
from sacrifice_env.sacrifice_v0 import parallel_env

# Poisson loss, Poisson interactions and exponential PL_dagger: every step draws randomness.
KW = dict(preset="meanfield", N=8, T=60.0, tau_p=5.0, initial_pl=2)


def _episode(seed, policy_seed=0, between_steps=None, env=None):
    env = parallel_env(**KW) if env is None else env
    return record_episode(env, seed, random_policy(policy_seed, 0.05), between_steps)


def test_same_seed_same_actions_same_episode():
    a, b = _episode(seed=11), _episode(seed=11)
    assert len(a) == parallel_env(**KW).config.n_steps + 1
    assert_same_frames(a, b)


def test_different_seed_different_episode():
    a, b = _episode(seed=11), _episode(seed=12)
    assert not frames_equal(a, b)


def test_reseeding_the_same_instance_repeats_the_episode():
    env = parallel_env(**KW)
    first = _episode(seed=5, env=env)
    _episode(seed=None, env=env)  # an unseeded episode in between moves the generator on
    assert_same_frames(first, _episode(seed=5, env=env))


def test_unseeded_reset_continues_the_generator():
    env = parallel_env(**KW)
    first = _episode(seed=5, env=env)
    assert not frames_equal(first, _episode(seed=None, env=env))


def test_global_random_states_change_nothing():
    reference = _episode(seed=7)

    def disturb(t):
        random.seed(t)
        random.random()
        np.random.seed(t)
        np.random.rand(3)
        torch.manual_seed(t)
        torch.rand(3)

    random.seed(123)
    np.random.seed(123)
    torch.manual_seed(123)
    assert_same_frames(reference, _episode(seed=7, between_steps=disturb))
    assert_same_frames(reference, _episode(seed=7))


def test_instances_do_not_share_random_state():
    reference = _episode(seed=3)
    env, other = parallel_env(**KW), parallel_env(**KW)
    other.reset(seed=3)
    rng = np.random.default_rng(99)

    def step_the_other(t):
        # the other instance, seeded alike, takes two steps (other actions) per step of env
        for _ in range(2):
            if not other.agents:
                other.reset()
            other.step({a: int(rng.random() < 0.3) for a in other.agents})

    assert_same_frames(reference, _episode(seed=3, env=env, between_steps=step_the_other))


def test_unseeded_instances_differ():
    # no class-level or module-level seed: two fresh instances draw different episodes
    assert not frames_equal(_episode(seed=None), _episode(seed=None))
