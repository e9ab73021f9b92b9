"""The size of the pool of PLs (issue #11): why decentralised rules fall short of the fixed pool.

Above the crossover the optimum is eq. 2's fixed configuration: N_PL robots are PLs for
the whole episode, chosen before it starts. A decentralised rule (the feedback rule, MAPPO,
IPPO, the generalist) has nobody to choose them. Each robot switches on what it observes, so
the number of PLs wanders. The productivity of a fixed pool is concave in N_PL near its
optimum, so a pool whose size wanders loses productivity even when its mean is right.

At each point of the training sweep (both presets) whose analytic optimum is a fixed pool,
this step evaluates every policy on the learned tables' protocol (``experiments.learned``:
``EVAL_RUNS[preset]`` runs a policy or training seed, seed 7, the steady state of the
paper's start). For each
it reports the distribution of the number of PLs over the steady swarm-steps: its mean,
its standard deviation, and the fixed pool's productivity averaged over it. That average is
what pools of those sizes would give if each size held long enough for the swarm to
settle, so it shows how much of a policy's gap to the fixed pool the wandering alone
explains. The fixed pool's productivity per N_PL is eq. 2 on ``meanfield``, whose
assumptions it shares; on ``paper_abm``, whose deterministic loss and smart collaboration
eq. 2 does not model, it is the simulated fixed configuration at every N_PL (as the
tables' search for the best fixed N_PL, on its seed 1000, but with as many runs each as
the evaluation gives a policy), and the fixed row is its best N_PL.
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

from .learned import EVAL_RUNS, EVAL_SEED, GENERALIST, PRESETS, policy_groups, runs_text

# the fixed pool's productivity per N_PL, per preset: what "curve" names in the CSV
CURVES = {"meanfield": "eq. 2", "paper_abm": "simulated fixed"}


def pool_points() -> tuple[tuple[str, float], ...]:
    """The sweep's (preset, r_int) whose analytic optimum is a fixed pool."""
    from train.sweep import R_INT, optimum_strategy

    return tuple((preset, r_int) for preset in PRESETS for r_int in R_INT[preset]
                 if optimum_strategy(preset, r_int) == "fixed")


def fixed_curve(cfg) -> np.ndarray:
    """The fixed pool's steady productivity for N_PL = 0..N on ``cfg`` (see the module)."""
    from .learned import fixed_by_simulation

    if cfg.preset == "meanfield":
        sizes = np.arange(cfg.N + 1)
        return np.asarray(analytic.fixed_mode_productivity(cfg.N, sizes, cfg.r_L, cfg.r_int),
                          dtype=float)
    # as many runs per N_PL as the evaluation gives a policy: with the search's 16 the
    # curve's noise (about 0.005) is as large as the gaps it is meant to explain
    return fixed_by_simulation(cfg, runs=EVAL_RUNS[cfg.preset])


def pool_row(base: dict, name: str, results: list, seeds: list[str], curve: np.ndarray) -> dict:
    """One policy's row from its evaluations (one per training seed, or one)."""
    pooled = Summary.of(np.concatenate([r.steady for r in results]))
    share = np.mean([r.pl_count for r in results], axis=0)  # every seed has as many runs
    sizes = np.arange(len(share))
    mean = float(share @ sizes)
    sd = float(np.sqrt(max(share @ sizes**2 - mean**2, 0.0)))
    return {**base, "policy": name, "steady_mean": pooled.mean, "steady_ci95": pooled.ci95,
            "runs": sum(r.runs for r in results), "training_seeds": " ".join(seeds),
            "pl_mean": mean, "pl_sd": sd, "curve_over_sizes": float(share @ curve)}


def point(preset: str, r_int: float, policies: Path, runs: int | None = None,
          search_cache: str | None = None,
          fields: dict | None = None) -> tuple[list[dict], np.ndarray]:
    """Every row of one (preset, r_int), and the fixed pool's productivity per N_PL;
    ``runs`` per policy or training seed (default: the tables', ``EVAL_RUNS[preset]``),
    ``fields`` overrides the preset's config (tests)."""
    import torch

    from baselines import FixedModes, OptimalFixed
    from train.policy import LearnedPolicy

    from .learned import feedback_policy

    torch.set_num_threads(1)
    runs = EVAL_RUNS[preset] if runs is None else runs
    cfg = make_config(preset, r_int=r_int, **(fields or {}))
    curve = fixed_curve(cfg)
    if preset == "meanfield":  # eq. 3's integer: eq. 2's best
        fixed_name, n_pl = "optimal_fixed", int(analytic.optimal_fixed_n_pl(cfg.N, cfg.r_L, r_int))
        fixed = OptimalFixed()
    else:  # the simulation's best N_PL, the tables' "best fixed (sim)"
        fixed_name, n_pl = "best_fixed_sim", int(curve.argmax())
        fixed = FixedModes(n_pl)
    base = {"preset": preset, "r_int": r_int, "curve": CURVES[preset], "n_pl_best": n_pl,
            "curve_best": float(curve[n_pl])}
    rows = []
    for name, policy in ((fixed_name, fixed),
                         ("feedback", feedback_policy(cfg, search_cache).policy)):
        rows.append(pool_row(base, name, [evaluate(policy, cfg, runs, seed=EVAL_SEED)], [],
                             curve))
    for name, files in policy_groups(preset, r_int, policies):
        results = [evaluate(LearnedPolicy(f), cfg, runs, seed=EVAL_SEED) for f in files]
        seeds = [f.stem.rsplit("_seed", 1)[1] for f in files]
        rows.append(pool_row(base, name, results, seeds, curve))
    return rows, curve


def pool(out: Path, policies: Path | None = None, runs: int | None = None,
         fields: dict | None = None,
         points: tuple[tuple[str, float], ...] | None = None) -> list[dict]:
    """Evaluate every pool point; write ``pool.csv`` and ``pool.png``."""
    from sacrifice_env.points import run_all

    policies = Path(policies) if policies is not None else out / "policies"
    points = pool_points() if points is None else points
    cache = out / "feedback_search.csv"
    cache = str(cache) if cache.exists() else None
    start = time.perf_counter()
    values = run_all(point, [(p, r, policies, runs, cache, fields) for p, r in points],
                     what="pool point", job="pool evaluation", workers=os.cpu_count() or 1,
                     desc="pool points")
    rows = [row for point_rows, _ in values for row in point_rows]
    prov = (f"sacrifice reproduce (the size of the pool of PLs): (preset, r_int) in "
            f"{list(points)}{', fields ' + repr(fields) if fields else ''}, "
            f"{runs_text((p for p, _ in points), runs)} runs per "
            f"policy or training seed, seed {EVAL_SEED}, steady state = last half; pl_mean, "
            f"pl_sd: the number of PLs over the steady swarm-steps; curve_over_sizes: the "
            f"fixed pool's productivity per N_PL (curve: eq. 2, or the simulated fixed "
            f"configurations, {EVAL_RUNS['paper_abm']} runs each, seed 1000) averaged over that "
            f"distribution; "
            f"policies from {policies}; commit {commit()}")
    write_atomic(out / "pool.csv", csv_text(rows, prov))
    _figure(out, rows, {point: curve for point, (_, curve) in zip(points, values)})
    print(f"sacrifice pool: {len(rows)} rows in {time.perf_counter() - start:.1f} s")
    return rows


def _figure(out: Path, rows: list[dict], curves: dict) -> None:
    """The fixed pool's productivity against N_PL at each point, and each policy's mean pool
    size +- its sd; a row of panels per preset."""
    import matplotlib.pyplot as plt

    presets = [p for p in PRESETS if any(q == p for q, _ in curves)]
    width = max(sum(q == p for q, _ in curves) for p in presets)
    fig, axes = plt.subplots(len(presets), width, figsize=(4.4 * width, 3.6 * len(presets)),
                             squeeze=False)
    colors = {"optimal_fixed": "k", "best_fixed_sim": "k", "feedback": "tab:green",
              "mappo": "tab:blue", "ippo": "tab:orange", GENERALIST: "tab:purple"}
    spare = []
    for line, preset in zip(axes, presets):
        points = [(q, r) for q, r in curves if q == preset]
        for ax in line[len(points):]:
            ax.axis("off")
            spare.append(ax)
        for ax, (_, r_int) in zip(line, points):
            curve = curves[(preset, r_int)]
            ax.plot(np.arange(len(curve)), curve, color="tab:gray", lw=1,
                    label=f"{CURVES[preset]} (fixed N_PL)")
            here = [r for r in rows if r["preset"] == preset and float(r["r_int"]) == r_int]
            for r in here:
                ax.errorbar(float(r["pl_mean"]), float(r["steady_mean"]),
                            xerr=float(r["pl_sd"]), fmt="o", ms=4, capsize=3,
                            color=colors.get(r["policy"], "tab:red"), label=r["policy"])
            # zoomed on the policies: the curve's top and the spread of their pools
            ax.set_xlim(0, min(len(curve) - 1, max(float(r["pl_mean"]) + 2 * float(r["pl_sd"])
                                                   for r in here) + 3))
            low = min(float(r["steady_mean"]) for r in here)
            high = max(max(float(r["steady_mean"]) for r in here), float(here[0]["curve_best"]))
            ax.set_ylim(low - 0.15 * (high - low) - 0.01, high + 0.1 * (high - low) + 0.005)
            ax.set_xlabel("number of PLs (mean ± sd over the steady state)")
            ax.set_ylabel("steady productivity")
            ax.set_title(f"{preset}, r_int = {r_int:g}/s")
    # one legend for every panel, in a spare panel if there is one (a legend inside a panel
    # covers some policy's point), else under the panels
    legend = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    if spare:
        spare[0].legend(legend.values(), legend.keys(), loc="center", fontsize=9)
    else:
        fig.legend(legend.values(), legend.keys(), loc="lower center", ncol=len(legend),
                   fontsize=8)
    fig.suptitle("The pool of PLs: a fixed one against decentralised rules")
    fig.tight_layout()
    save_figure(fig, out / "pool.png")
    plt.close(fig)


def readme_section(out: Path) -> list[str]:
    """The pool part of results/README.md."""
    rows = read_csv(out / "pool.csv")
    first = {}
    for r in rows:  # a point's first row is the fixed pool's, one evaluation: a policy's runs
        first.setdefault(r["preset"], r)
    runs = ", ".join(f"{r['runs']} on `{p}`" for p, r in first.items())
    lines = [
        "## The size of the pool of PLs (`pool.csv`, `pool.png`)",
        "",
        "Where the optimum is a fixed pool, the decentralised rules' pools wander. The number "
        f"of PLs over the steady swarm-steps (runs per policy or training seed: {runs}; seed "
        "7, seeds pooled), and the fixed pool's productivity averaged over that distribution: "
        "what pools of those sizes would give if each held until the swarm settled. The "
        "fixed pool's productivity per N_PL is eq. 2 on `meanfield`; on `paper_abm`, which "
        "eq. 2 does not model, it is the simulated fixed configuration at every N_PL (as many "
        "runs each as a policy, seed 1000), and the fixed row is its best N_PL.",
        "",
        "| preset | r_int | policy | productivity | PLs, mean ± sd | fixed pool over the "
        "sizes | fixed pool at the best N_PL |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['preset']} | {float(r['r_int']):g} | {r['policy']} | "
            f"{float(r['steady_mean']):.4f} ± {float(r['steady_ci95']):.4f} | "
            f"{float(r['pl_mean']):.2f} ± {float(r['pl_sd']):.2f} | "
            f"{float(r['curve_over_sizes']):.4f} ({r['curve']}) | "
            f"{float(r['curve_best']):.4f} (N_PL = {r['n_pl_best']}) |")
    return lines
