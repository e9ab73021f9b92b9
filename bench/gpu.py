"""The batched core and a MAPPO iteration on a CUDA device.

    .venv/bin/python bench/gpu.py [--device cuda] [--repeats 5]

Prints agent-steps/s of the core's step + observation on ``paper_abm`` (N=30, random
switching with p=0.02) for B from 1,024 to 65,536, and frames/s of collection and of the
PPO update of one MAPPO iteration (the networks and loss of ``bench/peers.py``) with the
env, the networks and the batch on the device. Medians of ``--repeats`` timed runs after
a warm-up, with the device synchronised around each timed run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sacrifice_env import Simulator, make_config  # noqa: E402

SWITCH_PROB = 0.02


def core_rate(device: torch.device, B: int, steps: int, repeats: int) -> float:
    cfg = make_config("paper_abm", initial_pl=5)
    sim = Simulator(cfg, device)
    gen = torch.Generator(device=device).manual_seed(0)
    plan = [torch.rand((B, cfg.N), device=device, generator=gen) < SWITCH_PROB for _ in range(16)]
    rates = []
    with torch.inference_mode():
        for _ in range(repeats + 1):
            state = sim.init(B)
            torch.cuda.synchronize(device)
            start = time.perf_counter()
            for k in range(steps):
                sim.step(state, plan[k % len(plan)], gen)
                sim.observe(state)
            torch.cuda.synchronize(device)
            rates.append(B * cfg.N * steps / (time.perf_counter() - start))
    return statistics.median(rates[1:])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if not torch.cuda.is_available():
        print("bench/gpu.py: no CUDA device here (torch.cuda.is_available() is False)")
        return 2
    device = torch.device(args.device)
    print(f"device: {torch.cuda.get_device_name(device)}, torch {torch.__version__}")
    for B in (1024, 4096, 16384, 65536):
        rate = core_rate(device, B, 200, args.repeats)
        print(f"batched core step+observe, N=30, B={B:6d}: {rate / 1e6:9.1f} M agent-steps/s")
    from peers import mappo_fps

    from sacrifice_env.torchrl_env import SacrificeEnv

    for envs in (256, 4096):
        env = SacrificeEnv(batch_size=envs, preset="paper_abm", initial_pl=5, device=device)
        env.set_seed(0)
        collect, update = mappo_fps(env, continuous=False, frames=envs * 100,
                                    repeats=args.repeats, minibatch=65536)
        print(f"MAPPO iteration, {envs} envs x 100 steps: collection {collect:,.0f} frames/s, "
              f"update {update:,.0f} frames/s (x 4 epochs)")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    raise SystemExit(main())
