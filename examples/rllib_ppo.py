"""RLlib's PPO on the PettingZoo env, one policy shared by every robot.

RLlib 2.x pins gymnasium 1.2.2, which this project's constraints (gymnasium 1.4) do not
pick, so it has a virtual environment of its own:

    python -m venv .venv-rllib
    .venv-rllib/bin/pip install torch==2.13.0             # the CPU build, first
    .venv-rllib/bin/pip install "torch==2.13.0" "ray[rllib]" -e .
    .venv-rllib/bin/python examples/rllib_ppo.py --iters 2

The env goes through RLlib's ``ParallelPettingZooEnv``; every robot maps to the one
policy ``"shared"``.
"""

from __future__ import annotations

import argparse

from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from sacrifice_env import sacrifice_v0


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iters", type=int, default=10, help="PPO iterations")
    parser.add_argument("--T", type=float, default=200.0, help="episode length, seconds")
    parser.add_argument("--batch", type=int, default=4000, help="env steps per iteration")
    args = parser.parse_args(argv)
    fields = dict(preset="meanfield", r_int=3.0, T=args.T)
    register_env("sacrifice_v0", lambda _: ParallelPettingZooEnv(sacrifice_v0.parallel_env(**fields)))
    config = (PPOConfig()
              .environment("sacrifice_v0")
              .env_runners(num_env_runners=0)
              .training(train_batch_size=args.batch, minibatch_size=min(args.batch, 512),
                        num_epochs=2)
              .multi_agent(policies={"shared"},
                           policy_mapping_fn=lambda agent_id, *a, **k: "shared")
              .debugging(seed=0))
    algo = config.build_algo()
    results = []
    for i in range(args.iters):
        result = algo.train()
        runners = result.get("env_runners", {})
        ret = runners.get("episode_return_mean", float("nan"))
        print(f"iteration {i + 1}: mean episode return (sum over robots) {ret:.3f}", flush=True)
        results.append(result)
    algo.stop()
    return results


if __name__ == "__main__":
    main()
