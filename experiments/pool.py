"""The size of the pool of PLs (issue #11): why decentralised rules fall short of the fixed pool.

Above the crossover the optimum is eq. 2's fixed configuration: N_PL robots are PLs for
the whole episode, chosen before it starts. A decentralised rule (the feedback rule, MAPPO,
IPPO, the generalist) has nobody to choose them. Each robot switches on what it observes, so
the number of PLs wanders. Eq. 2 is concave in N_PL near its optimum, so a pool whose size
wanders loses productivity even when its mean is right.

At each ``meanfield`` point of the training sweep whose optimum is a fixed pool, this step
evaluates every policy on the learned tables' protocol (``experiments.learned``: 64 runs a
policy or training seed, seed 7, the steady state of the paper's start). For each it
reports the distribution of the number of PLs over the steady swarm-steps: its mean, its
standard deviation, and eq. 2 averaged over it. That average is what pools of those sizes
would give if each size held long enough for the swarm to settle, so it shows how much of
a policy's gap to the fixed pool the wandering alone explains.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from sacrifice_env import analytic
from sacrifice_env.config import make_config
from sacrifice_env.evaluate import Summary, evaluate
from sacrifice_env.outputs import commit, csv_text, read_csv, save_figure, write_atomic

from .learned import ALGOS, EVAL_RUNS, EVAL_SEED, GENERALIST, GENERALIST_GLOB

PRESET = "meanfield"


def pool_points() -> tuple[float, ...]:
    """The sweep's ``meanfield`` rates whose analytic optimum is a fixed pool."""
    from train.sweep import R_INT

    out = []
    for r_int in R_INT[PRESET]:
        cfg = make_config(PRESET, r_int=r_int)
        if analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p).strategy == "fixed":
            out.append(r_int)
    return tuple(out)


def pool_row(base: dict, name: str, results: list, seeds: list[str], cfg) -> dict:
    """One policy's row from its evaluations (one per training seed, or one)."""
    pooled = Summary.of(np.concatenate([r.steady for r in results]))
    share = np.mean([r.pl_count for r in results], axis=0)  # every seed has as many runs
    sizes = np.arange(len(share))
    mean = float(share @ sizes)
    sd = float(np.sqrt(max(share @ sizes**2 - mean**2, 0.0)))
    eq2 = np.asarray(analytic.fixed_mode_productivity(cfg.N, sizes, cfg.r_L, cfg.r_int),
                     dtype=float)
    return {**base, "policy": name, "steady_mean": pooled.mean, "steady_ci95": pooled.ci95,
            "runs": sum(r.runs for r in results), "training_seeds": " ".join(seeds),
            "pl_mean": mean, "pl_sd": sd, "eq2_over_sizes": float(share @ eq2)}


def point(r_int: float, policies: Path, runs: int = EVAL_RUNS, search_cache: str | None = None,
          fields: dict | None = None) -> list[dict]:
    """Every row of one r_int; ``fields`` overrides the preset's config (tests shorten it)."""
    import torch

    from baselines import OptimalFixed
    from train.policy import LearnedPolicy
    from train.sweep import run_name

    from .learned import feedback_policy

    torch.set_num_threads(1)
    cfg = make_config(PRESET, r_int=r_int, **(fields or {}))
    n_pl = int(analytic.optimal_fixed_n_pl(cfg.N, cfg.r_L, r_int))
    base = {"r_int": r_int, "n_pl_best": n_pl,
            "eq2_best": float(analytic.fixed_mode_productivity(cfg.N, n_pl, cfg.r_L, r_int))}
    rows = []
    for name, policy in (("optimal_fixed", OptimalFixed()),
                         ("feedback", feedback_policy(cfg, search_cache).policy)):
        rows.append(pool_row(base, name, [evaluate(policy, cfg, runs, seed=EVAL_SEED)], [], cfg))
    groups = [(algo, run_name(algo, PRESET, r_int, 0).removesuffix("0") + "*.pt")
              for algo in ALGOS] + [(GENERALIST, GENERALIST_GLOB)]
    for name, pattern in groups:
        files = sorted(Path(policies).glob(pattern))
        if files:
            results = [evaluate(LearnedPolicy(f), cfg, runs, seed=EVAL_SEED) for f in files]
            seeds = [f.stem.rsplit("_seed", 1)[1] for f in files]
            rows.append(pool_row(base, name, results, seeds, cfg))
    return rows


def pool(out: Path, policies: Path | None = None, runs: int = EVAL_RUNS,
         fields: dict | None = None, points: tuple[float, ...] | None = None) -> list[dict]:
    """Evaluate every pool point; write ``pool.csv`` and ``pool.png``."""
    from sacrifice_env.points import run_all

    policies = Path(policies) if policies is not None else out / "policies"
    points = pool_points() if points is None else points
    cache = out / "feedback_search.csv"
    cache = str(cache) if cache.exists() else None
    start = time.perf_counter()
    values = run_all(point, [(r, policies, runs, cache, fields) for r in points],
                     what="pool point", job="pool evaluation", workers=os.cpu_count() or 1,
                     desc="pool points")
    rows = [row for point_rows in values for row in point_rows]
    prov = (f"sacrifice reproduce (the size of the pool of PLs): preset {PRESET}, r_int in "
            f"{list(points)}{', fields ' + repr(fields) if fields else ''}, {runs} runs per "
            f"policy or training seed, seed {EVAL_SEED}, steady state = last half; pl_mean, "
            f"pl_sd: the number of PLs over the steady swarm-steps; eq2_over_sizes: eq. 2 "
            f"averaged over that distribution; policies from {policies}; commit {commit()}")
    write_atomic(out / "pool.csv", csv_text(rows, prov))
    _figure(out, rows)
    print(f"sacrifice pool: {len(rows)} rows in {time.perf_counter() - start:.1f} s")
    return rows


def _figure(out: Path, rows: list[dict]) -> None:
    """Eq. 2 against N_PL at each point, and each policy's mean pool size +- its sd."""
    import matplotlib.pyplot as plt

    points = sorted({float(r["r_int"]) for r in rows})
    fig, axes = plt.subplots(1, len(points), figsize=(4.4 * len(points), 3.6), squeeze=False)
    colors = {"optimal_fixed": "k", "feedback": "tab:green", "mappo": "tab:blue",
              "ippo": "tab:orange", GENERALIST: "tab:purple"}
    for ax, r_int in zip(axes[0], points):
        cfg = make_config(PRESET, r_int=r_int)
        sizes = np.arange(cfg.N + 1)
        ax.plot(sizes, analytic.fixed_mode_productivity(cfg.N, sizes, cfg.r_L, r_int),
                color="tab:gray", lw=1, label="eq. 2 (fixed N_PL)")
        here = [r for r in rows if float(r["r_int"]) == r_int]
        for r in here:
            ax.errorbar(float(r["pl_mean"]), float(r["steady_mean"]), xerr=float(r["pl_sd"]),
                        fmt="o", ms=4, capsize=3, color=colors.get(r["policy"], "tab:red"),
                        label=r["policy"])
        # zoomed on the policies: the curve's top and the spread of their pools
        ax.set_xlim(0, min(cfg.N, max(float(r["pl_mean"]) + 2 * float(r["pl_sd"])
                                      for r in here) + 3))
        low = min(float(r["steady_mean"]) for r in here)
        high = max(max(float(r["steady_mean"]) for r in here), float(here[0]["eq2_best"]))
        ax.set_ylim(low - 0.15 * (high - low) - 0.01, high + 0.1 * (high - low) + 0.005)
        ax.set_xlabel("number of PLs (mean ± sd over the steady state)")
        ax.set_ylabel("steady productivity")
        ax.set_title(f"meanfield, r_int = {r_int:g}/s")
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("The pool of PLs: a fixed one against decentralised rules")
    fig.tight_layout()
    save_figure(fig, out / "pool.png")
    plt.close(fig)


def readme_section(out: Path) -> list[str]:
    """The pool part of results/README.md."""
    rows = read_csv(out / "pool.csv")
    lines = [
        "## The size of the pool of PLs (`pool.csv`, `pool.png`)",
        "",
        "Where the optimum is a fixed pool (eq. 2), the decentralised rules' pools wander. "
        "The number of PLs over the steady swarm-steps (64 runs per policy or training seed, "
        "seed 7, seeds pooled), and eq. 2 averaged over that distribution: what pools of "
        "those sizes would give if each held until the swarm settled.",
        "",
        "| r_int | policy | productivity | PLs, mean ± sd | eq. 2 over the sizes | "
        "eq. 2 at the best N_PL |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {float(r['r_int']):g} | {r['policy']} | "
            f"{float(r['steady_mean']):.4f} ± {float(r['steady_ci95']):.4f} | "
            f"{float(r['pl_mean']):.2f} ± {float(r['pl_sd']):.2f} | "
            f"{float(r['eq2_over_sizes']):.4f} | "
            f"{float(r['eq2_best']):.4f} (N_PL = {r['n_pl_best']}) |")
    return lines
