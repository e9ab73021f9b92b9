"""Throughput of this tree against another checkout, interleaved, as median ratios.

    git worktree add /tmp/old <revision>
    .venv/bin/python bench/compare_trees.py /tmp/old [--rounds 6] [--repeats 3]

Runs ``bench/throughput.py --quick`` of each tree in turn (old, new, new, old, old, ...),
each in a fresh process with that tree first on ``PYTHONPATH``, so that both see the same
machine load over the same minutes. For every figure the script prints (env-steps/s and
agent-steps/s per setting) it reports the median over rounds of each tree and the median
of the per-round ratios new / old, which is what a claim like "within 5%" should rest on.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
# "<label>:   5,570 env-steps/s" or "<label>:   0.23 M agent-steps/s"
FIGURE = re.compile(r"^(?P<label>[^:]+):\s+(?P<value>[\d,.]+)( M)? (?P<unit>env-steps/s|agent-steps/s)")


def run_once(tree: Path, repeats: int) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, str(tree / "bench" / "throughput.py"), "--quick",
                          "--repeats", str(repeats)], cwd=tree, env=env, check=True,
                         capture_output=True, text=True).stdout
    figures = {}
    for line in out.splitlines():
        match = FIGURE.match(line)
        if match:
            label = " ".join(match["label"].split())
            figures[label] = float(match["value"].replace(",", ""))
    return figures


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", type=Path, help="the other checkout (e.g. a git worktree)")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3, help="throughput.py's --repeats")
    args = parser.parse_args(argv)
    if not (args.old / "bench" / "throughput.py").exists():
        parser.error(f"old: {args.old} has no bench/throughput.py")
    if args.rounds < 1 or args.repeats < 1:
        parser.error("--rounds and --repeats must be >= 1")
    runs = {"old": [], "new": []}
    trees = [("old", args.old.resolve()), ("new", HERE)]
    for i in range(args.rounds):
        # the order alternates, so that whatever favours the first (or second) run of a
        # round favours both trees equally
        for name, tree in trees if i % 2 == 0 else trees[::-1]:
            runs[name].append(run_once(tree, args.repeats))
        print(f"round {i + 1}/{args.rounds} done", file=sys.stderr, flush=True)
    labels = [k for k in runs["new"][0] if k in runs["old"][0]]
    print(f"{'setting':<62} {'old':>10} {'new':>10} {'new/old':>8} (median of {args.rounds} "
          "per-round ratios)")
    for label in labels:
        old = [r[label] for r in runs["old"]]
        new = [r[label] for r in runs["new"]]
        ratios = [n / o for n, o in zip(new, old)]
        print(f"{label:<62} {statistics.median(old):>10,.2f} {statistics.median(new):>10,.2f} "
              f"{statistics.median(ratios):>8.3f}  (range {min(ratios):.3f}-{max(ratios):.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
