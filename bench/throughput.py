"""Throughput of the PettingZoo env and of the batched core, as medians of repeated runs.

    .venv/bin/python bench/throughput.py [--repeats 5] [--quick]

Prints env-steps/s and agent-steps/s of ``sacrifice_v0.parallel_env`` at N=30 (actions
precomputed, so the env is what is timed) and agent-steps/s of the batched core at N=30
for B in {1, 64, 1024, 8192}, on the ``paper_abm`` preset with fixed roles (5 PLs) and
with random switching; then what the input checks cost (the core's switch validation
against ``validate=False``, the env's copy of its observations). Also records the machine,
thread count and package versions.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import pettingzoo
import torch

from sacrifice_env import Simulator, make_config, sacrifice_v0


def bench_pettingzoo(steps: int, repeats: int, switch_prob: float) -> list[float]:
    env = sacrifice_v0.parallel_env(preset="paper_abm", initial_pl=5)
    agents = env.possible_agents
    rng = np.random.default_rng(0)
    plan = [
        dict(zip(agents, (rng.random(len(agents)) < switch_prob).astype(int).tolist()))
        for _ in range(steps)
    ]
    rates = []
    for _ in range(repeats + 1):  # the first run warms up
        env.reset(seed=0)
        start = time.perf_counter()
        for actions in plan:
            env.step(actions)
        rates.append(steps / (time.perf_counter() - start))
    return rates[1:]


def bench_core(B: int, steps: int, repeats: int, switch_prob: float,
               validate: bool = True) -> list[float]:
    cfg = make_config("paper_abm", initial_pl=5)
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(0)
    act_gen = torch.Generator().manual_seed(1)
    plan = [torch.rand((B, cfg.N), generator=act_gen) < switch_prob for _ in range(min(steps, 64))]
    rates = []
    with torch.inference_mode():
        for _ in range(repeats + 1):
            state = sim.init(B)
            start = time.perf_counter()
            for k in range(steps):
                sim.step(state, plan[k % len(plan)], gen, validate=validate)
                sim.observe(state)
            rates.append(B * cfg.N * steps / (time.perf_counter() - start))
    return rates[1:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per figure (median)")
    parser.add_argument("--quick", action="store_true", help="fewer steps per run")
    args = parser.parse_args()
    scale = 0.2 if args.quick else 1.0

    print(f"machine: {platform.machine()} {platform.processor() or ''} cores={os.cpu_count()} "
          f"torch threads={torch.get_num_threads()}")
    print(f"python {platform.python_version()}, torch {torch.__version__}, numpy {np.__version__}, "
          f"pettingzoo {pettingzoo.__version__}")
    print("config: paper_abm (N=30, dt=0.02 s, periodic r_int=10/s, deterministic tau_L), "
          "initial_pl=5")
    print()
    for label, p in (("fixed roles (all keep)", 0.0), ("random switching p=0.05", 0.05)):
        rates = bench_pettingzoo(int(4000 * scale), args.repeats, p)
        med = statistics.median(rates)
        print(f"PettingZoo parallel env, N=30, {label}: {med:10,.0f} env-steps/s "
              f"{med * 30:12,.0f} agent-steps/s  (min {min(rates):,.0f}, max {max(rates):,.0f})")
    print()
    for B in (1, 64, 1024, 8192):
        steps = max(20, int({1: 4000, 64: 2000, 1024: 400, 8192: 100}[B] * scale))
        for label, p in (("fixed", 0.0), ("switching", 0.05)):
            rates = bench_core(B, steps, args.repeats, p)
            med = statistics.median(rates)
            print(f"batched core step+observe, N=30, B={B:5d}, {label:9s}: "
                  f"{med / 1e6:8.2f} M agent-steps/s  ({med / (B * 30):10,.0f} steps/s)")
    bench_checks(args.repeats, scale)


def bench_checks(repeats: int, scale: float) -> None:
    """What the input checks cost: the core's switch validation (on for every caller but
    the env adapters) against its fast path, interleaved so that both see the same machine,
    and the copies the PettingZoo env makes of what it returns, against its step."""
    print()
    for B in (1, 64):
        steps = int({1: 4000, 64: 2000}[B] * scale)
        on, off = [], []
        for _ in range(repeats):
            on += bench_core(B, steps, 1, 0.05, validate=True)
            off += bench_core(B, steps, 1, 0.05, validate=False)
        print(f"core switch check, B={B:3d}: validate=True {statistics.median(on) / 1e6:6.2f}, "
              f"validate=False {statistics.median(off) / 1e6:6.2f} M agent-steps/s, "
              f"ratio {statistics.median(on) / statistics.median(off):.3f}")
    env = sacrifice_v0.parallel_env(preset="paper_abm", initial_pl=5)
    env.reset(seed=0)
    step_rate = statistics.median(bench_pettingzoo(int(4000 * scale), repeats, 0.05))
    obs = env._obs
    start = time.perf_counter()
    n = 20000
    for _ in range(n):
        obs.copy()
    copy_us = (time.perf_counter() - start) / n * 1e6
    print(f"PettingZoo env: step {1e6 / step_rate:6.1f} us, of which the observation copy "
          f"{copy_us:.2f} us ({copy_us * step_rate / 1e6:.1%})")


if __name__ == "__main__":
    main()
