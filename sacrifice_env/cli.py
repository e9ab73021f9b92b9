"""The ``sacrifice`` command line.

    sacrifice demo [--runs 32] [--seed 0] [--r-int 10] [--out results/demo_paper_abm.csv]

``demo`` simulates the ``paper_abm`` preset (paper section 5) in one batch of swarms under
three strategies and prints the simulated productivity next to the mean-field prediction:
fixed modes at the best integer N_PL of eq. (3) with basic collaboration (eq. 2), the same
with smart collaboration (no closed form; eq. 2 is its basic-collaboration reference), and
individual mode-switching (eq. 6). It writes the table as CSV, atomically.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from . import analytic
from .config import make_config
from .core import AgentState, Simulator

OBS_LOST, OBS_MODE_PL = 1, 4


def _positive_int(name: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an int >= 1, got {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be an int >= 1, got {value}")
        return value
    return parse


def _positive_float(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a float > 0, got {text!r}") from None
        if not math.isfinite(value) or value <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be a finite float > 0, got {value}")
        return value
    return parse


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be an int >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed must be an int >= 0, got {value}")
    return value


def simulate(cfg, policy: str, runs: int, seed: int, progress: bool = True) -> dict[str, np.ndarray]:
    """Run ``runs`` swarms of ``cfg`` in one batch under ``policy`` ("fixed" or
    "individual"); returns per-run productivity over the episode and over its second half."""
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(seed)
    state = sim.init(runs)
    half = cfg.n_steps // 2
    late = torch.zeros(runs, dtype=torch.float64)
    steps = tqdm(range(cfg.n_steps), desc=f"{policy:>10s}", unit="step", leave=False,
                 disable=not progress)
    with torch.inference_mode():
        for k in steps:
            if policy == "fixed":
                switch = torch.zeros((runs, cfg.N), dtype=torch.bool)
            else:
                obs = sim.observe(state)
                switch = (obs[..., OBS_LOST] > 0) | (obs[..., OBS_MODE_PL] > 0)
            sim.step(state, switch, gen)
            if k >= half:
                code = sim.agent_state(state)
                late += (code == AgentState.DR_NotLost).to(torch.float64).mean(dim=1)
        episode = sim.productivity(state).mean(dim=1)
    return {"episode": episode.numpy(), "steady": (late / (cfg.n_steps - half)).numpy()}


def _ci95(x: np.ndarray) -> float:
    return 1.96 * float(np.std(x, ddof=1)) / math.sqrt(len(x)) if len(x) > 1 else math.nan


def _commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename, so an interrupted
    run leaves the previous file whole."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def demo(args: argparse.Namespace) -> int:
    base = make_config("paper_abm", r_int=args.r_int)
    n_pl = int(analytic.optimal_fixed_n_pl(base.N, base.r_L, base.r_int))
    eq2 = float(analytic.fixed_mode_productivity(base.N, n_pl, base.r_L, base.r_int))
    eq6 = float(analytic.individual_switching_productivity(base.r_L, base.tau_p))
    rows = []
    cases = [
        ("fixed N_PL=%d, basic" % n_pl, base.replace(initial_pl=n_pl, collaboration="basic"),
         "fixed", eq2, "eq. 2"),
        ("fixed N_PL=%d, smart" % n_pl, base.replace(initial_pl=n_pl, collaboration="smart"),
         "fixed", eq2, "eq. 2 (basic)"),
        ("individual switching", base.replace(initial_pl=0), "individual", eq6, "eq. 6"),
    ]
    for label, cfg, policy, prediction, source in tqdm(cases, desc="strategies", unit="case",
                                                        disable=args.json):
        res = simulate(cfg, policy, args.runs, args.seed, progress=not args.json)
        rows.append({
            "strategy": label,
            "sim_steady_mean": float(res["steady"].mean()),
            "sim_steady_ci95": _ci95(res["steady"]),
            "sim_episode_mean": float(res["episode"].mean()),
            "sim_episode_ci95": _ci95(res["episode"]),
            "analytic": prediction,
            "analytic_source": source,
            "ratio_steady_to_analytic": float(res["steady"].mean()) / prediction,
        })

    provenance = (f"# sacrifice demo --runs {args.runs} --seed {args.seed} --r-int {args.r_int}; "
                  f"preset paper_abm (N={base.N}, tau_L={base.tau_L:.2f} s, tau_p={base.tau_p:g} s, "
                  f"T={base.T:g} s, dt={base.dt:g} s); commit {_commit()}\n")
    buf = io.StringIO()
    buf.write(provenance)
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    if args.out is not None:
        write_atomic(Path(args.out), buf.getvalue())

    if args.json:
        print(json.dumps({"config": {"preset": "paper_abm", "r_int": args.r_int,
                                     "runs": args.runs, "seed": args.seed}, "rows": rows}, indent=2))
        return 0
    print(f"paper_abm: N={base.N}, r_int={base.r_int:g}/s, tau_L={base.tau_L:.2f} s, "
          f"tau_p={base.tau_p:g} s, T={base.T:g} s; {args.runs} runs, seed {args.seed}")
    print("productivity <Pi/N>: simulated (steady state = second half; whole episode) "
          "vs mean-field")
    print(f"{'strategy':<24s} {'steady state':>16s} {'episode':>16s} {'analytic':>9s}  "
          f"{'sim/analytic':>12s}  source")
    for r in rows:
        print(f"{r['strategy']:<24s} {r['sim_steady_mean']:8.4f} ± {r['sim_steady_ci95']:.4f} "
              f"{r['sim_episode_mean']:8.4f} ± {r['sim_episode_ci95']:.4f} {r['analytic']:9.4f}  "
              f"{r['ratio_steady_to_analytic']:12.3f}  {r['analytic_source']}")
    print("± is a 95% confidence interval over runs. The simulation's loss is deterministic "
          "(lost tau_L after a correction) where eqs. 2 and 6 assume a memoryless rate 1/tau_L;\n"
          "individual switching is then periodic (tau_L + tau_p + 2 dt), so its half-episode "
          "average depends on the phase and its whole-episode one is the fairer figure.")
    if args.out is not None:
        print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sacrifice", description="sacrifice_env command line")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="simulate paper_abm and compare with the mean-field model",
                       description=__doc__.split("\n\n")[2])
    p.add_argument("--runs", type=_positive_int("--runs"), default=32,
                   help="swarms simulated per strategy, in one batch (default 32)")
    p.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    p.add_argument("--r-int", type=_positive_float("--r-int"), default=10.0,
                   help="swarm-wide interaction rate r_int in 1/s (default 10)")
    p.add_argument("--out", default="results/demo_paper_abm.csv",
                   help="CSV to write (default results/demo_paper_abm.csv)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(func=demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
