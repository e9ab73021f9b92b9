"""Cost per step of each scenario beyond the paper, against the paper's path it extends.

    .venv/bin/python bench/scenarios.py [--repeats 7] [--steps 2000] [--threads 1]

For every scenario task of the suite (``sacrifice_env.tasks``) and the observation columns
beyond the paper's, the batched core's time per step and observation (B swarms of N = 30,
random switching at 1% a step) on its base preset with and without the scenario's fields,
as medians of ``--repeats`` interleaved runs, and their ratio. The runs
alternate between the two configs so that a drift in the machine's speed hits both.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch

from sacrifice_env import Simulator, make_config
from sacrifice_env.tasks import TASKS

# (scenario, base preset, its fields): the settings of the suite's scenario tasks, and the
# observation columns beyond the paper's (no task: they change what a robot sees, not the
# dynamics), as experiments.observations sets them
SCENARIOS = tuple((t.scenario, t.preset, t.fields) for t in TASKS.values()
                  if t.scenario != "paper") + (
    ("observations", "meanfield", {"r_int": 1.0, "observe_corrective": True,
                                   "tau_memory": 500.0}),)


def seconds_per_step(cfg, B: int, steps: int, seed: int = 0) -> float:
    """One step and one observation (what an env does per step), averaged over ``steps``."""
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(seed)
    state = sim.init(B, gen)
    plan = torch.rand((steps, B, cfg.N), generator=torch.Generator().manual_seed(1)) < 0.01
    start = time.perf_counter()
    for k in range(steps):
        sim.step(state, plan[k], gen, validate=False)
        sim.observe(state)
        if int(state.t[0]) >= cfg.n_steps:
            sim.reset(state, torch.ones(B, dtype=torch.bool), generator=gen)
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch", type=int, nargs="+", default=[64, 1024])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} thread(s), {args.steps} steps a run, median of "
          f"{args.repeats}")
    print(f"{'scenario':13s} {'preset':10s} {'B':>5s} {'paper us/step':>14s} "
          f"{'scenario us/step':>17s} {'ratio':>6s}")
    for name, preset, fields in SCENARIOS:
        # the base keeps T and r_int, so that both reset equally often and meet as often
        base = make_config(preset, **{k: v for k, v in fields.items() if k in ("T", "r_int")})
        scenario = make_config(preset, **fields)
        for B in args.batch:
            seconds_per_step(base, B, 50)  # warm up
            times = {"paper": [], "scenario": []}
            for _ in range(args.repeats):
                for key, cfg in (("paper", base), ("scenario", scenario)):
                    times[key].append(seconds_per_step(cfg, B, args.steps))
            p, s = (statistics.median(times[k]) * 1e6 for k in ("paper", "scenario"))
            print(f"{name:13s} {preset:10s} {B:5d} {p:14.1f} {s:17.1f} {s / p:6.3f}")


if __name__ == "__main__":
    main()
