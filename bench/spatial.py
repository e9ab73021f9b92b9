"""The spatial model's two speed targets (paper section 6), as medians of repeated runs.

    .venv/bin/python bench/spatial.py [--repeats 5]

1. The 30-run ten-walker experiment for every strategy of paper section 6.2 at the
   project's alpha: fixed modes, individual switching, collaborative switching, and
   collaborative with the most central robot started as PL (finding that robot included).
   Target: at most 30 s.
2. The PettingZoo env on ``cylinder10``: env-steps/s over whole episodes with resets (each
   reset places the trajectories anew and builds the line-of-sight table), random switching
   at p = 0.05 precomputed. Target: at least 2,000 env-steps/s.

Also prints the machine, thread count and package versions.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch

from sacrifice_env import make_config, sacrifice_v0
from sacrifice_env.evaluate import evaluate
from experiments.hardware import ALPHA, RUNS, SEED, _adaptive, central_robot


def walkers_once() -> dict[str, float]:
    from baselines import FixedModes, IndividualSwitching

    cfg = make_config("cylinder10")
    seconds = {}
    for name, policy in (("fixed", FixedModes(0)), ("individual", IndividualSwitching()),
                         ("collaborative", _adaptive(ALPHA))):
        start = time.perf_counter()
        evaluate(policy, cfg, RUNS, SEED)
        seconds[name] = time.perf_counter() - start
    start = time.perf_counter()
    central = central_robot(cfg, RUNS, SEED)
    first = torch.zeros((RUNS, cfg.N), dtype=torch.bool)
    first[torch.arange(RUNS), central] = True
    evaluate(_adaptive(ALPHA), cfg, RUNS, SEED, initial_pl=first)
    seconds["central robot PL"] = time.perf_counter() - start
    seconds["all"] = sum(seconds.values())
    return seconds


def pettingzoo_rate(episodes: int) -> float:
    env = sacrifice_v0.parallel_env(preset="cylinder10")
    agents = env.possible_agents
    rng = np.random.default_rng(0)
    n = env.config.n_steps
    plan = [dict(zip(agents, (rng.random(len(agents)) < 0.05).astype(int).tolist())) for _ in range(n)]
    start = time.perf_counter()
    for e in range(episodes):
        env.reset(seed=e)
        for actions in plan:
            env.step(actions)
    return episodes * n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=2, help="PettingZoo episodes per repeat")
    args = parser.parse_args()
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
          f"torch {torch.__version__} with {torch.get_num_threads()} threads, python "
          f"{platform.python_version()}")
    walkers_once()  # warm-up
    runs = [walkers_once() for _ in range(args.repeats)]
    print(f"\nten walkers, {RUNS} runs x 200 s, alpha = {ALPHA:g} (median of {args.repeats}):")
    for key in runs[0]:
        print(f"  {key:18s} {statistics.median(r[key] for r in runs):6.2f} s")
    total = statistics.median(r["all"] for r in runs)
    print(f"  target <= 30 s: {'met' if total <= 30 else 'missed'}")
    pettingzoo_rate(1)  # warm-up
    rates = [pettingzoo_rate(args.episodes) for _ in range(args.repeats)]
    rate = statistics.median(rates)
    print(f"\nPettingZoo env on cylinder10, resets included (median of {args.repeats}): "
          f"{rate:,.0f} env-steps/s ({rate * 10:,.0f} agent-steps/s); "
          f"target >= 2,000: {'met' if rate >= 2000 else 'missed'}")


if __name__ == "__main__":
    main()
