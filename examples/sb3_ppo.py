"""Stable-Baselines3 PPO on the PettingZoo env, through SuperSuit's conversions.

    .venv/bin/python examples/sb3_ppo.py                  # 50,000 steps, a few minutes
    .venv/bin/python examples/sb3_ppo.py --steps 2048 --T 20

SuperSuit turns the parallel env into a vector env with one entry per robot, so a single
PPO policy is shared by all robots and trained on their experience (parameter sharing,
independent learners). The team reward is every robot's, so this is a decentralised
learner on a shared reward. The learned policy is then evaluated on fresh episodes and
compared with individual switching, the paper's simplest rule.
"""

from __future__ import annotations

import argparse

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

from sacrifice_env import sacrifice_v0


def episode_return(env, act, seed: int) -> float:
    observations, infos = env.reset(seed=seed)
    total = 0.0
    while env.agents:
        actions = {a: act(observations[a], infos[a]) for a in env.agents}
        observations, rewards, _, _, infos = env.step(actions)
        total += rewards["robot_0"]  # the team return: <Pi/N>
    return total


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=50_000, help="PPO timesteps (robot-steps)")
    parser.add_argument("--T", type=float, default=200.0, help="episode length, seconds")
    parser.add_argument("--episodes", type=int, default=3, help="evaluation episodes")
    args = parser.parse_args(argv)
    fields = dict(preset="meanfield", r_int=3.0, T=args.T)
    vec = ss.pettingzoo_env_to_vec_env_v1(sacrifice_v0.parallel_env(**fields))
    vec = ss.concat_vec_envs_v1(vec, 1, num_cpus=0, base_class="stable_baselines3")
    # SuperSuit's vector env has no seed(), which PPO(seed=...) calls: seed the rest here
    set_random_seed(0)
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=320, verbose=0)  # 30 robots x 64
    model.learn(total_timesteps=args.steps)
    env = sacrifice_v0.parallel_env(**fields)
    learned = [episode_return(env, lambda o, i: int(model.predict(o)[0]), 1000 + k)
               for k in range(args.episodes)]
    individual = [episode_return(env, lambda o, i: int(i["state"] in (1, 3)), 1000 + k)
                  for k in range(args.episodes)]
    result = {"ppo": float(np.mean(learned)), "individual": float(np.mean(individual))}
    print(f"<Pi/N> over {args.episodes} episodes: SB3 PPO {result['ppo']:.3f}, "
          f"individual switching {result['individual']:.3f}")
    return result


if __name__ == "__main__":
    main()
