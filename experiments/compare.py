"""One table for one setting: the analytic optimum and the baselines, analytic and simulated.

The simulated figures are steady-state <Pi/N> (last half of the episode) with 95%
confidence intervals over runs; ratios are to the analytic optimum. The mean-field model
assumes basic collaboration, so its comparison with simulation is fair on configs that
use it (the ``meanfield`` preset does).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sacrifice_env import analytic
from sacrifice_env.config import SwarmConfig
from sacrifice_env.evaluate import evaluate, predict
from sacrifice_env.outputs import commit, csv_text, save_figure, write_atomic


def compare(cfg: SwarmConfig, runs: int, seed: int, alpha: float, progress: bool = False):
    from baselines import AdaptiveSwitching, IndividualSwitching, OptimalFixed

    opt = analytic.analytic_optimum(cfg.N, cfg.r_L, cfg.r_int, cfg.tau_p)
    best = float(opt.productivity)
    strategy = str(opt.strategy)
    param = float(opt.parameter)
    detail = {"fixed": f"N_PL={param:.2f} (eq. 3)", "fixed_integer": f"N_PL={param:.0f}",
              "individual": "eq. 6", "collaborative": f"r_ms={param:.3g}/s"}[strategy]
    rows = [{
        "strategy": f"analytic optimum: {strategy}, {detail}", "analytic": best,
        "sim_steady_mean": np.nan, "sim_steady_ci95": np.nan, "sim_episode_mean": np.nan,
        "analytic_to_optimum": 1.0, "sim_to_optimum": np.nan,
    }]
    for policy, label in (
        (OptimalFixed(), "optimal fixed, N_PL={n}"),
        (IndividualSwitching(), "individual switching"),
        (AdaptiveSwitching(alpha=alpha, rate="all"), f"adaptive, alpha={alpha:g}"),
    ):
        res = evaluate(policy, cfg, runs, seed, progress=progress)
        pred = predict(policy, cfg)
        s = res.steady_summary
        rows.append({
            "strategy": label.format(n=policy.initial_pl(cfg)), "analytic": pred,
            "sim_steady_mean": s.mean, "sim_steady_ci95": s.ci95,
            "sim_episode_mean": res.episode_summary.mean,
            "analytic_to_optimum": pred / best, "sim_to_optimum": s.mean / best,
        })
    return rows


def _label(cfg: SwarmConfig) -> str:
    return f"{cfg.preset or 'custom'}_rint{cfg.r_int:g}"


def provenance(cfg: SwarmConfig, args) -> str:
    sets = "".join(f" --set {k}={v!r}" for k, v in args.set)
    return (f"sacrifice compare --preset {args.preset}{sets} --runs {args.runs} --seed {args.seed} "
            f"--alpha {args.alpha}; N={cfg.N} r_L={cfg.r_L:g} r_int={cfg.r_int:g} tau_p={cfg.tau_p:g} "
            f"T={cfg.T:g} dt={cfg.dt:g} loss={cfg.loss} interactions={cfg.interactions} "
            f"collaboration={cfg.collaboration}; commit {commit()}")


def write_outputs(rows, cfg: SwarmConfig, args, out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stem = out_dir / f"compare_{_label(cfg)}"
    write_atomic(stem.with_suffix(".csv"), csv_text(rows, provenance(cfg, args)))
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    labels = [r["strategy"].replace(", ", "\n", 1) for r in rows]
    x = np.arange(len(rows))
    ax.bar(x - 0.18, [r["analytic"] for r in rows], 0.36, label="mean-field (analytic)",
           color="#8c8c8c")
    sim = [r["sim_steady_mean"] for r in rows]
    ci = [r["sim_steady_ci95"] for r in rows]
    ax.bar(x + 0.18, sim, 0.36, yerr=ci, capsize=3, label="simulated, steady state (95% CI)",
           color="#2a7ab9")
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("productivity ⟨Π/N⟩")
    ax.set_title(f"{cfg.preset}: N={cfg.N}, r_int={cfg.r_int:g}/s, r_L={cfg.r_L:g}/s, "
                 f"τ_p={cfg.tau_p:g} s; {args.runs} runs", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_ylim(0, max(r["analytic"] for r in rows) * 1.35)
    save_figure(fig, stem.with_suffix(".png"))
    plt.close(fig)


def print_table(rows, cfg: SwarmConfig, args) -> None:
    print(f"{cfg.preset}: N={cfg.N}, r_int={cfg.r_int:g}/s, r_L={cfg.r_L:g}/s, tau_p={cfg.tau_p:g} s, "
          f"T={cfg.T:g} s; {args.runs} runs, seed {args.seed}")
    print("steady-state productivity <Pi/N> (simulated: last half of the episode, 95% CI)")
    print(f"{'strategy':<44s} {'analytic':>9s} {'simulated':>17s} {'analytic/opt':>12s} "
          f"{'sim/opt':>8s}")
    for r in rows:
        sim = ("" if np.isnan(r["sim_steady_mean"])
               else f"{r['sim_steady_mean']:.4f} ± {r['sim_steady_ci95']:.4f}")
        ratio = "" if np.isnan(r["sim_to_optimum"]) else f"{r['sim_to_optimum']:.3f}"
        print(f"{r['strategy']:<44s} {r['analytic']:9.4f} {sim:>17s} "
              f"{r['analytic_to_optimum']:12.3f} {ratio:>8s}")
    if args.out_dir:
        print(f"wrote {Path(args.out_dir) / ('compare_' + _label(cfg))}.csv and .png")
