"""What one training run of the sweep costs on this machine, by thread count.

    .venv/bin/python bench/train_cost.py [--algo ippo] [--preset meanfield] [--r-int 0.5]
                                         [--iters 4] [--threads 1 2] [--rounds 2]
                                         [--against /tmp/old]

Runs the first ``--iters`` iterations of one point of ``train.sweep`` (its recipe, seed 0,
one evaluation at the end) in a fresh process per (thread count, round), the thread
counts interleaved round by round so that each sees the same machine load. Prints, per
thread count, the medians over iterations and rounds of one iteration's collection and
update seconds, one periodic evaluation's seconds, what a run pays once (building it, the
adaptive rule's reference evaluation, the checkpoint), and what they make of a whole run
of the recipe: its iterations times an iteration, its evaluations, and the once. The
first iteration of each process is left out of the medians (it warms up the allocator
and the caches).
Nothing else should run meanwhile: the figures are for the machine as it is.

``--against TREE`` (another checkout, e.g. ``git worktree add /tmp/old <revision>``) runs
that tree's trainer beside this one's in every round, the two in alternating order, and
adds the median over rounds of each round's ratio this tree / the other, per thread count:
what a claim that a change made training faster should rest on.

The projection is a lower bound. Measured on IPPO meanfield r_int = 0.5 (seed 0), it
said 661 s on one thread and 526 s on two where the whole runs took 824 s and 613 s: the
evaluation of an actor three iterations old took 3 s, while the whole runs' wall time,
less their collection, update and setup, comes to 8-11 s an evaluation; and the
one-thread run's iterations were slower too (a median of 18 s against 16 s; something
else ran beside it part of the time).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

CHILD = """
import json, sys, time, torch
from pathlib import Path
sys.path.insert(0, {here!r})
import train.mappo as mappo
from train.sweep import point_argv
torch.set_num_threads({threads})
spent = {{"_evaluation": 0.0, "_baseline_row": 0.0}}
def timed(name):
    fn = getattr(mappo, name)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[name] += time.perf_counter() - start
    setattr(mappo, name, wrapper)
for name in spent:
    timed(name)
argv = point_argv({algo!r}, {preset!r}, {r_int!r}, 0, Path({out!r}))
argv += ["--total-iters", "{iters}", "--eval-every", "{iters}", "--checkpoint-every", "{iters}"]
start = time.perf_counter()
rows = mappo.train(mappo.parse_args(argv))
wall = time.perf_counter() - start
print(json.dumps({{"wall": wall, "rows": rows, "eval": spent["_evaluation"],
                  "baseline": spent["_baseline_row"]}}))
"""


def recipe(algo: str, preset: str, r_int: float) -> tuple[int, int]:
    """The recipe's iterations and its evaluations in a whole run."""
    sys.path.insert(0, str(HERE))
    from train.mappo import parse_args
    from train.sweep import point_argv

    args = parse_args(point_argv(algo, preset, r_int, 0, Path("unused")))
    evals = args.total_iters // args.eval_every if args.eval_every else 0
    if args.eval_every and args.total_iters % args.eval_every:
        evals += 1
    return args.total_iters, evals


def one_run(algo: str, preset: str, r_int: float, iters: int, threads: int,
            tree: Path = HERE) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        code = CHILD.format(here=str(tree), threads=threads, algo=algo, preset=preset,
                            r_int=r_int, out=str(Path(tmp) / "run"), iters=iters)
        env = dict(os.environ, OMP_NUM_THREADS=str(threads))
        out = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, check=True,
                             capture_output=True, text=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    rows = result["rows"]
    collect = [r["frames"] / (r["iteration"] * r["collect_fps"]) for r in rows]
    update = [r["seconds"] - c for r, c in zip(rows, collect)]
    once = result["wall"] - sum(r["seconds"] for r in rows) - result["eval"]
    return {"collect": collect[1:], "update": update[1:], "eval": result["eval"], "once": once}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=("mappo", "ippo"), default="ippo")
    parser.add_argument("--preset", default="meanfield")
    parser.add_argument("--r-int", type=float, default=0.5)
    parser.add_argument("--iters", type=int, default=4, help="iterations per process (>= 2)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--against", type=Path, default=None, metavar="TREE",
                        help="another checkout to run beside this one in every round")
    args = parser.parse_args(argv)
    if args.iters < 2:
        parser.error(f"--iters {args.iters} out of range: must be >= 2 (the first is warm-up)")
    if args.rounds < 1 or any(t < 1 for t in args.threads):
        parser.error("--rounds and every --threads must be >= 1")
    if args.against is not None and not (args.against / "train" / "mappo.py").exists():
        parser.error(f"--against {args.against}: no train/mappo.py there")
    total_iters, evals = recipe(args.algo, args.preset, args.r_int)
    print(f"{args.algo} {args.preset} r_int={args.r_int:g}: recipe of {total_iters} "
          f"iterations and {evals} evaluations; {args.iters} iterations x {args.rounds} "
          f"rounds per thread count; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores")
    trees = [("this", HERE)] + ([("other", args.against.resolve())] if args.against else [])
    jobs = [(name, tree, t) for t in args.threads for name, tree in trees]
    runs = {(name, t): [] for name, _, t in jobs}
    for k in range(args.rounds):
        for name, tree, t in jobs if k % 2 == 0 else jobs[::-1]:
            start = time.perf_counter()
            runs[(name, t)].append(one_run(args.algo, args.preset, args.r_int, args.iters, t,
                                           tree))
            label = f" {name} tree," if args.against else ""
            print(f"  round {k + 1},{label} {t} thread(s): {time.perf_counter() - start:.0f} s",
                  flush=True)

    def summary(results: list[dict]) -> dict:
        collect = statistics.median(c for r in results for c in r["collect"])
        update = statistics.median(u for r in results for u in r["update"])
        evaluation = statistics.median(r["eval"] for r in results)
        once = statistics.median(r["once"] for r in results)
        return {"collect": collect, "update": update, "eval": evaluation, "once": once,
                "whole": total_iters * (collect + update) + evals * evaluation + once}

    tree_column = f"{'tree':>6} " if args.against else ""
    print(f"{tree_column}{'threads':>7} {'collect s/it':>12} {'update s/it':>12} {'eval s':>8} "
          f"{'once s':>8} {'whole run s':>12}")
    for (name, t), results in runs.items():
        m = summary(results)
        tree_cell = f"{name:>6} " if args.against else ""
        print(f"{tree_cell}{t:>7} {m['collect']:>12.2f} {m['update']:>12.2f} {m['eval']:>8.1f} "
              f"{m['once']:>8.1f} {m['whole']:>12.0f}")
    print("once: building the env, the collector and the networks, the reference "
          "evaluation of the adaptive rule and the checkpoint, paid once a run")
    if args.against:
        print(f"this / other, the median of the {args.rounds} rounds' ratios (range):")
        for t in args.threads:
            pairs = [(summary([a]), summary([b]))
                     for a, b in zip(runs[("this", t)], runs[("other", t)])]
            cells = []
            for key in ("collect", "update", "whole"):
                ratios = [a[key] / b[key] for a, b in pairs]
                cells.append(f"{key} {statistics.median(ratios):.3f} "
                             f"({min(ratios):.3f}-{max(ratios):.3f})")
            print(f"  {t} thread(s): " + ", ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
