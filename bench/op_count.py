"""Torch operations per step of the core's default paths: a count that machine noise
cannot blur, to put beside the timings of ``bench/compare_trees.py``.

    .venv/bin/python bench/op_count.py [--steps 200] [--scenarios]
    PYTHONPATH=/tmp/old .venv/bin/python bench/op_count.py   # another checkout's core

At small batches a step costs about its number of operations times their dispatch
overhead, so two trees whose default path dispatches the same operations run it at the
same speed whatever their timings say on a noisy machine. For each preset (N = 30, random
switching at 1% a step, B = 64) it prints the aten operations per step + observation,
counted with a ``TorchDispatchMode`` over ``--steps`` steps; ``--scenarios`` adds the
scenario tasks of the suite, each against its preset.
"""

from __future__ import annotations

import argparse
from collections import Counter

import torch
from torch.utils._python_dispatch import TorchDispatchMode

import sacrifice_env
from sacrifice_env import Simulator, make_config


class Count(TorchDispatchMode):
    def __init__(self) -> None:
        super().__init__()
        self.ops: Counter = Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.ops[str(func.overloadpacket)] += 1
        return func(*args, **(kwargs or {}))


def ops_per_step(cfg, steps: int, B: int = 64) -> tuple[float, Counter]:
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(0)
    state = sim.init(B, gen)
    plan = torch.rand((steps, B, cfg.N), generator=torch.Generator().manual_seed(1)) < 0.01
    for k in range(5):  # caches filled before counting
        sim.step(state, plan[k], gen, validate=False)
        sim.observe(state)
    counter = Count()
    with counter:
        for k in range(steps):
            sim.step(state, plan[k], gen, validate=False)
            sim.observe(state)
    return sum(counter.ops.values()) / steps, counter.ops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--scenarios", action="store_true",
                        help="also every scenario task of the suite against its preset")
    args = parser.parse_args()
    print(f"sacrifice_env from {sacrifice_env.__file__}")
    for preset in ("paper_abm", "meanfield"):
        per_step, _ = ops_per_step(make_config(preset, N=30), args.steps)
        print(f"{preset:10s} B=64: {per_step:7.2f} aten operations per step + observation")
    if args.scenarios:
        from sacrifice_env.tasks import TASKS

        print("scenario tasks against their preset (the same T and r_int):")
        for t in TASKS.values():
            if t.scenario == "paper":
                continue
            base = make_config(t.preset, **{k: v for k, v in t.fields.items()
                                            if k in ("T", "r_int")})
            ops, _ = ops_per_step(t.config, args.steps)
            ref, _ = ops_per_step(base, args.steps)
            print(f"{t.name:26s} {ops:7.2f} against {ref:7.2f} ({ops / ref:5.2f}x)")


if __name__ == "__main__":
    main()
