"""``sacrifice reproduce``: rebuild every well-mixed table and figure in ``results/``.

- Fig. 4a/4b, from the mean-field model at the paper's parameters (N=30, r_L=0.04/s,
  tau_p=100 s, alpha=0.01): ``fig4_analytic.csv``, ``fig4a.png``, ``fig4b.png``.
- Fig. 5a/5b/5c, the ``paper_abm`` preset over a 30 x 30 grid of r_int x N_PL/N, one
  run per cell (900 runs per figure, one batch each): fixed modes with basic and with
  smart collaboration, and collaborative switching with the adaptive rule (alpha=1) from
  each initial configuration: ``fig5_sim.csv``, ``fig5a.png``, ``fig5b.png``, ``fig5c.png``.
- The default comparison (``sacrifice compare``): ``compare_meanfield_rint1.{csv,png}``.
- The learned policies committed under ``results/policies/`` (trained by ``train.sweep``,
  which is not part of this command), evaluated against the optimum and the baselines:
  ``learned_meanfield.csv``, ``learned_paper_abm.csv``, ``fig4b_learned.png``; then the
  steps that look closer at them: the sacrifice dilemma (``dilemma.csv``) and, not with
  ``--quick``, the pool of PLs (``pool.csv``), the swarm in lockstep (``lockstep.csv``)
  and the tables on other runs (``heldup.csv``).
- Two regimes in one swarm (``mix.csv``, ``mix.png``; not with ``--quick``): individual
  switchers mixed by hand into a pool near the crossover, what a rule that reads the regime
  from its own rates pays there.
- More observations (``observations.csv``, ``observations.png``; not with ``--quick``):
  the hand rule and the generalists on the config with the columns beyond the paper's,
  with and without ``memory_gossip``, on ``meanfield`` and at ``paper_abm``'s points.
- The optimum over all policies of the ``meanfield`` count MDP (``count_mdp``), certified:
  ``certified_optimum.csv``, ``fig_certified_policy.png``.
- Section 6.2's sensitivity to the geometry the project chose (sensing range, detection
  rate, body radius): ``sensitivity_cylinder10.csv``, ``.png``.
- The task suite beyond the paper (``sacrifice benchmark``; not with ``--quick``): every
  baseline and the learned generalist on every task, ``benchmark.csv``, ``benchmark.png``,
  from the references in ``benchmark_references.csv`` (computed where missing).
- ``README.md``: what each figure shows and the paper-vs-project table, with numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sacrifice_env import analytic
from sacrifice_env.config import make_config
from sacrifice_env.outputs import commit, csv_text, read_csv, save_figure, write_atomic

from .sweep import run_sweep

FIG4 = dict(N=30, r_L=0.04, tau_p=100.0, alpha=0.01)
FIG4_N_PL = (1, 2, 5, 10, 15, 20, 25)
FIG5_R_INT = np.geomspace(10**-0.5, 10**3.5, 30)
FIG5_N_PL = list(range(30))
FIG5_ALPHA = 1.0
FIG5_SEED = 0


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --- Fig. 4 --------------------------------------------------------------------------------
def fig4(out: Path) -> list[dict]:
    N, r_L, tau_p, alpha = FIG4["N"], FIG4["r_L"], FIG4["tau_p"], FIG4["alpha"]
    r_int = np.geomspace(1e-3, 1e3, 121)
    opt = analytic.analytic_optimum(N, r_L, r_int, tau_p)
    rows = []
    for i, r in enumerate(r_int):
        row = {"r_int": float(r)}
        for n in FIG4_N_PL:
            row[f"fixed_n_pl_{n}"] = float(analytic.fixed_mode_productivity(N, n, r_L, r))
        row.update({
            "optimal_pl_fraction": float(analytic.optimal_pl_fraction(N, r_L, r)),
            "optimal_fixed": float(opt.by_strategy["fixed"][i]),
            "optimal_fixed_integer": float(opt.by_strategy["fixed_integer"][i]),
            "individual": float(analytic.individual_switching_productivity(r_L, tau_p)),
            "adaptive": float(analytic.adaptive_productivity(N, r_L, r, tau_p, alpha)),
            "optimum": float(opt.productivity[i]),
            "optimum_strategy": str(opt.strategy[i]),
        })
        rows.append(row)
    prov = (f"sacrifice reproduce (Fig. 4): analytic.py at N={N} r_L={r_L} tau_p={tau_p} "
            f"alpha={alpha}, 121 r_int from 1e-3 to 1e3; commit {commit()}")
    write_atomic(out / "fig4_analytic.csv", csv_text(rows, prov))
    plot_fig4(out)
    return rows


def plot_fig4(out: Path) -> None:
    plt = _plt()
    rows = read_csv(out / "fig4_analytic.csv")
    r = np.array([float(x["r_int"]) for x in rows])
    col = lambda name: np.array([float(x[name]) for x in rows])  # noqa: E731
    fig, ax = plt.subplots(figsize=(6, 4))
    cmap = plt.get_cmap("viridis")
    for k, n in enumerate(FIG4_N_PL):
        ax.plot(r, col(f"fixed_n_pl_{n}"), color=cmap(k / (len(FIG4_N_PL) - 1)),
                label=f"$N_{{PL}}$={n}")
    ax.plot(r, col("optimal_fixed"), "k-", lw=2, label="optimal $N_{PL}$ (eq. 3)")
    ax.set_xscale("log")
    ax.set_xlabel("swarm interaction rate $r_{int}$ (1/s)")
    ax.set_ylabel("productivity ⟨Π/N⟩")
    ax.set_title("Fig. 4a: fixed modes, eq. 2 (N=30, $r_L$=0.04/s)", fontsize=10)
    ax.legend(fontsize=8, ncol=2)
    ax.set_ylim(0, 1)
    save_figure(fig, out / "fig4a.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(r, col("optimal_fixed"), "k-", lw=2, label="optimal fixed (eq. 2 at eq. 3)")
    ax.plot(r, col("individual"), "k:", lw=2, label="individual switching (eq. 6)")
    ax.plot(r, col("adaptive"), "r-", lw=2, label="adaptive, $r_{MS}$=0.01/$r_{int}$ (eq. 7)")
    ax.plot(r, col("optimum"), "--", color="#2a7ab9", lw=1.5, label="analytic optimum")
    ax.set_xscale("log")
    ax.set_xlabel("swarm interaction rate $r_{int}$ (1/s)")
    ax.set_ylabel("productivity ⟨Π/N⟩")
    ax.set_title("Fig. 4b: mode switching (N=30, $r_L$=0.04/s, $τ_p$=100 s)", fontsize=10)
    ax.legend(fontsize=8)
    ax.set_ylim(0, 1)
    save_figure(fig, out / "fig4b.png")
    plt.close(fig)


# --- Fig. 5 --------------------------------------------------------------------------------
FIG5_CASES = (("5a", "fixed", "basic"), ("5b", "fixed", "smart"), ("5c", "adaptive", "smart"))


def _fig5_case(fig: str, policy_name: str, collaboration: str, quick: bool) -> tuple[list, float]:
    """One Fig. 5 panel: a 30 x 30 sweep as one batch (run in a worker process)."""
    import torch

    from baselines import AdaptiveSwitching, FixedModes

    # one core per panel: at 900 swarms most ops are below torch's threading grain anyway
    torch.set_num_threads(1)
    policy = FixedModes(0) if policy_name == "fixed" else AdaptiveSwitching(alpha=FIG5_ALPHA,
                                                                             rate="all")
    r_ints = FIG5_R_INT[::5] if quick else FIG5_R_INT
    n_pls = FIG5_N_PL[::5] if quick else FIG5_N_PL
    cfg = make_config("paper_abm", collaboration=collaboration)
    start = time.perf_counter()
    rows = [{"figure": fig, "policy": policy.name, "collaboration": collaboration,
             "r_int": row["r_int"], "n_pl": row["initial_pl"],
             "steady": row["steady_mean"], "episode": row["episode_mean"]}
            for row in run_sweep(policy, cfg, "r_int", list(r_ints), "initial_pl", n_pls, 1,
                                 FIG5_SEED)]
    return rows, time.perf_counter() - start


def fig5(out: Path, quick: bool = False) -> list[dict]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    workers = max(1, min(len(FIG5_CASES), os.cpu_count() or 1))
    context = multiprocessing.get_context("spawn")  # a clean interpreter, no forked torch state
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        # the switching panel is the longest: started first, the two fixed ones share the
        # other worker
        futures = {case: pool.submit(_fig5_case, *case, quick) for case in reversed(FIG5_CASES)}
        rows = []
        for case in FIG5_CASES:
            part, seconds = futures[case].result()
            fig = case[0]
            rows += part
            print(f"Fig. {fig}: {len(part)} runs in {seconds:.1f} s")
    cfg = make_config("paper_abm")
    n_r, n_n = (6, 6) if quick else (len(FIG5_R_INT), len(FIG5_N_PL))
    prov = (f"sacrifice reproduce (Fig. 5): preset paper_abm (N={cfg.N}, tau_L={cfg.tau_L:.2f} s "
            f"deterministic, periodic interactions, tau_p={cfg.tau_p:g} s, T={cfg.T:g} s, "
            f"dt={cfg.dt:g} s), {n_r} r_int x {n_n} N_PL, one run each, seed "
            f"{FIG5_SEED}; 5a fixed basic, 5b fixed smart, 5c adaptive alpha={FIG5_ALPHA} "
            f"(rate=all, warm-up) smart; commit {commit()}")
    write_atomic(out / "fig5_sim.csv", csv_text(rows, prov))
    plot_fig5(out)
    return rows


def _fig5_table(out: Path):
    rows = read_csv(out / "fig5_sim.csv")
    table = {}
    for r in rows:
        table.setdefault(r["figure"], {})[(float(r["r_int"]), int(r["n_pl"]))] = float(r["episode"])
    return table


def plot_fig5(out: Path) -> None:
    plt = _plt()
    table = _fig5_table(out)
    cfg = make_config("paper_abm")
    N, r_L = cfg.N, cfg.r_L
    r_dense = np.geomspace(FIG5_R_INT[0], FIG5_R_INT[-1], 200)
    cmap = plt.get_cmap("viridis")
    titles = {"5a": "Fig. 5a: fixed modes, basic collaboration",
              "5b": "Fig. 5b: fixed modes, smart collaboration"}
    for fig_id, title in titles.items():
        pts = table[fig_id]
        fig, ax = plt.subplots(figsize=(6.4, 4))
        r = np.array([k[0] for k in pts])
        n = np.array([k[1] for k in pts])
        sc = ax.scatter(r, list(pts.values()), c=n / N, cmap=cmap, s=12, vmin=0, vmax=1,
                        label="simulation (one run each)")
        for frac in (0.1, 0.3, 0.5, 0.7):
            ax.plot(r_dense, analytic.fixed_mode_productivity(N, frac * N, r_L, r_dense),
                    color=cmap(frac), lw=1)
        ax.plot([], [], color="grey", lw=1, label="eq. 2 at $N_{PL}/N$ = 0.1, 0.3, 0.5, 0.7")
        fig.colorbar(sc, ax=ax, label="$N_{PL}/N$")
        ax.set_xscale("log")
        ax.set_xlabel("swarm interaction rate $r_{int}$ (1/s)")
        ax.set_ylabel("productivity ⟨Π/N⟩ over 200 s")
        ax.set_title(f"{title} (paper_abm)", fontsize=10)
        ax.set_ylim(0, 1)
        ax.legend(fontsize=8, loc="upper left")
        save_figure(fig, out / f"fig{fig_id}.png")
        plt.close(fig)

    pts = table["5c"]
    r_vals = sorted({k[0] for k in pts})
    per_r = np.array([[pts[(r, n)] for n in sorted({k[1] for k in pts})] for r in r_vals])
    fig, ax = plt.subplots(figsize=(6.4, 4))
    ax.fill_between(r_vals, per_r.min(1), per_r.max(1), color="orange", alpha=0.35,
                    label="range over initial $N_{PL}$")
    ax.plot(r_vals, per_r.mean(1), "-o", color="darkorange", ms=3, label="mean over initial $N_{PL}$")
    ax.plot(r_dense, analytic.adaptive_productivity(N, r_L, r_dense, cfg.tau_p, FIG5_ALPHA), "r--",
            label="analytic adaptive, $r_{MS}$ = 1/$r_{int}$ (eq. 7)")
    ax.set_xscale("log")
    ax.set_xlabel("swarm interaction rate $r_{int}$ (1/s)")
    ax.set_ylabel("productivity ⟨Π/N⟩ over 200 s")
    ax.set_title("Fig. 5c: collaborative switching, $r_{MS}$ = 1/$\\hat r$ (paper_abm, smart)",
                 fontsize=10)
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8, loc="upper left")
    save_figure(fig, out / "fig5c.png")
    plt.close(fig)


# --- the paper-vs-project table ------------------------------------------------------------------
def claims(out: Path) -> list[tuple[str, str, str, str]]:
    """(claim, paper, project's numbers, verdict) for paper sections 4-5."""
    f4 = read_csv(out / "fig4_analytic.csv")
    col = lambda name: np.array([float(x[name]) for x in f4])  # noqa: E731
    r4 = col("r_int")
    fixed_monotone = all(np.all(np.diff(col(f"fixed_n_pl_{n}")) >= -1e-12) for n in FIG4_N_PL)
    fstar = col("optimal_pl_fraction")
    ratio = col("adaptive") / col("optimum")
    worst = int(np.argmin(ratio))
    rows = [
        ("Fixed modes: productivity rises with r_int for every N_PL (Fig. 4a)", "yes",
         f"all {len(FIG4_N_PL)} curves non-decreasing over r_int 1e-3..1e3: {fixed_monotone}",
         "reproduced" if fixed_monotone else "not reproduced"),
        ("Optimal PL fraction falls as r_int grows (eq. 3)", "yes",
         f"f* = {fstar[0]:.3f} at r_int=1e-3, {fstar[60]:.3f} at 1, {fstar[-1]:.3f} at 1e3; "
         f"monotone: {bool(np.all(np.diff(fstar) < 0))}",
         "reproduced" if np.all(np.diff(fstar) < 0) else "not reproduced"),
        ("Adaptive switching (alpha=0.01) is near-optimal at every r_int (Fig. 4b)", "yes",
         f"adaptive / optimum: min {ratio.min():.3f} at r_int={r4[worst]:.3g}, "
         f"{np.mean(ratio >= 0.95):.0%} of r_int within 5%",
         "not reproduced near the crossover" if ratio.min() < 0.95 else "reproduced"),
    ]
    t = _fig5_table(out)
    cfg = make_config("paper_abm")
    keys = sorted(k for k in t["5a"] if k[1] > 0)
    sim = np.array([t["5a"][k] for k in keys])
    eq2 = np.array([analytic.fixed_mode_productivity(cfg.N, k[1], cfg.r_L, k[0]) for k in keys])
    err = sim - eq2
    rows.append(("Simulation tracks eq. 2 in basic fixed mode (Fig. 5a)", "close alignment, "
                 "minor transient deviations",
                 f"{len(keys)} runs with N_PL >= 1: sim - eq. 2 mean {err.mean():+.3f}, "
                 f"mean |.| {np.abs(err).mean():.3f}, max |.| {np.abs(err).max():.3f}, "
                 f"correlation {np.corrcoef(sim, eq2)[0, 1]:.3f}",
                 "reproduced" if np.abs(err).mean() < 0.05 else "not reproduced"))
    paired = [(t["5b"][k], t["5a"][k]) for k in keys]
    gain = np.array([b - a for b, a in paired])
    rows.append(("Smart collaboration raises fixed-mode productivity (Fig. 5b vs 5a)",
                 "significantly higher",
                 f"higher in {np.mean(gain > 0):.0%} of {len(keys)} runs, mean gain "
                 f"{gain.mean():+.3f} (max {gain.max():+.3f})",
                 "reproduced" if np.mean(gain > 0) > 0.8 else "not reproduced"))
    r_vals = sorted({k[0] for k in t["5c"]})
    mean_c = np.array([np.mean([v for k, v in t["5c"].items() if k[0] == r]) for r in r_vals])
    ana_c = analytic.adaptive_productivity(cfg.N, cfg.r_L, np.array(r_vals), cfg.tau_p, FIG5_ALPHA)
    beats = mean_c > ana_c
    rows.append(("Collaborative switching mostly beats the analytic adaptive scheme, alpha=1 "
                 "(Fig. 5c)", "mostly",
                 f"mean over initial configurations above eq. 7 at {beats.sum()} of {len(r_vals)} "
                 f"r_int values (mean difference {np.mean(mean_c - ana_c):+.3f})",
                 "reproduced" if beats.mean() > 0.5 else "not reproduced"))
    spread = lambda fig, r: np.ptp([v for k, v in t[fig].items() if k[0] == r])  # noqa: E731
    s_fixed = np.array([spread("5b", r) for r in r_vals])
    s_switch = np.array([spread("5c", r) for r in r_vals])
    hi = np.array(r_vals) >= 100
    rows.append(("Switching narrows the spread over initial configurations; some dependence "
                 "remains at high r_int", "yes",
                 f"range over N_PL, mean over r_int: fixed (5b) {s_fixed.mean():.3f}, switching "
                 f"(5c) {s_switch.mean():.3f}; narrower at {np.mean(s_switch < s_fixed):.0%} of r_int; "
                 f"5c range at r_int >= 100: {s_switch[hi].mean():.3f}",
                 "reproduced" if s_switch.mean() < s_fixed.mean() else "not reproduced"))
    return rows


# --- the certified optimum (issue #15) ------------------------------------------------------
CERTIFIED_R_INT = (0.01, 0.3, 0.5, 0.7, 1.0, 3.0, 100.0)  # the learned sweep's meanfield grid
POLICY_MAP_R_INT = 1.0


def certified(out: Path, quick: bool = False) -> list[dict]:
    """The optimum over all policies of the meanfield count MDP at Fig. 4's parameters,
    beside the family optimum: ``certified_optimum.csv`` and ``fig_certified_policy.png``."""
    from sacrifice_env.count_mdp import certified_optimum

    N, r_L, tau_p = FIG4["N"], FIG4["r_L"], FIG4["tau_p"]
    rows, solutions = [], {}
    for r in (0.3, 3.0) if quick else CERTIFIED_R_INT:
        start = time.perf_counter()
        sol = solutions[r] = certified_optimum(N, r_L, r, tau_p)
        opt = analytic.analytic_optimum(N, r_L, r, tau_p)
        n_int = int(analytic.optimal_fixed_n_pl(N, r_L, r))
        rows.append({
            "r_int": r, "family_optimum": float(opt.productivity),
            "family_strategy": str(opt.strategy),
            "best_integer_fixed": float(analytic.fixed_mode_productivity(N, n_int, r_L, r)),
            "individual": float(analytic.individual_switching_productivity(r_L, tau_p)),
            "certified_lower": sol.lower, "certified_upper": sol.upper,
            "iterations": sol.iterations, "seconds": time.perf_counter() - start,
        })
    prov = (f"sacrifice reproduce (count MDP, sacrifice_env.count_mdp): N={N}, r_L={r_L}, "
            f"tau_p={tau_p}, policy iteration + certificate; commit {commit()}")
    write_atomic(out / "certified_optimum.csv", csv_text(rows, prov))
    policy_map = solutions.get(POLICY_MAP_R_INT) or certified_optimum(N, r_L, POLICY_MAP_R_INT,
                                                                      tau_p)
    plot_certified_policy(out, policy_map)
    return rows


def plot_certified_policy(out: Path, sol) -> None:
    """What the optimal centralised controller does with no robot in PL_dagger, over the
    PL count and the lost count (the rest are not-lost DRs)."""
    plt = _plt()
    from matplotlib.colors import ListedColormap

    N = sol.N
    labels = ["no switch", "lost DRs -> PL_dagger", "PLs -> DR",
              "lost -> PL_dagger and PLs -> DR", "not-lost DRs -> PL_dagger"]
    grid = np.full((N + 1, N + 1), np.nan)
    for P in range(N + 1):
        for L in range(N + 1 - P):
            n2, l2, d2, p2 = sol.action(N - P - L, L, 0, P)
            released, sacrificed_lost = P - p2, L - l2
            sacrificed = d2 - sacrificed_lost
            grid[L, P] = (4 if sacrificed > 0 else
                          3 if released and sacrificed_lost else
                          2 if released else 1 if sacrificed_lost else 0)
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    cmap = ListedColormap(["#f0f0f0", "#d95f02", "#1b9e77", "#7570b3", "#e7298a"])
    ax.imshow(grid, origin="lower", cmap=cmap, vmin=-0.5, vmax=4.5, aspect="auto")
    ax.set_xlabel("PLs P")
    ax.set_ylabel("lost DRs L")
    ax.set_title(f"optimal centralised decision, r_int = {sol.r_int:g}/s, no robot in PL†\n"
                 f"(N = {N}; not-lost DRs = N - P - L); gain {sol.gain:.5f}", fontsize=9)
    present = sorted({int(v) for v in grid[np.isfinite(grid)]})
    handles = [plt.Rectangle((0, 0), 1, 1, color=cmap(i)) for i in present]
    ax.legend(handles, [labels[i] for i in present], fontsize=7, loc="upper right")
    save_figure(fig, out / "fig_certified_policy.png")
    plt.close(fig)


def certified_section(out: Path) -> list[str]:
    rows = read_csv(out / "certified_optimum.csv")
    lines = [
        "## The optimum over all policies (`meanfield`, count MDP)",
        "",
        "`certified_optimum.csv`: the best long-run productivity of a centralised controller "
        "that sees every count and may switch any robots at any moment, an upper bound on "
        "every decentralised policy (`sacrifice_env.count_mdp`: policy iteration on the "
        "uniformised count chain, with certified lower and upper bounds). Fig. 4's "
        "parameters, N = 30:",
        "",
        "| r_int | family optimum (eq. 2-8) | best integer fixed (eq. 2) | certified optimum | "
        "family - certified | seconds |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = float(r["certified_lower"]), float(r["certified_upper"])
        lines.append(f"| {float(r['r_int']):g} | {float(r['family_optimum']):.6f} "
                     f"({r['family_strategy']}) | {float(r['best_integer_fixed']):.6f} | "
                     f"{lo:.7f}-{hi:.7f} | {float(r['family_optimum']) - hi:.1e} | "
                     f"{float(r['seconds']):.1f} |")
    lines += [
        "",
        "No state-dependent policy does better than the better of individual switching and "
        "the best integer fixed configuration: the certified optimum equals one of them at "
        "every point. Above the crossover the family optimum relaxes N_PL to a real number, "
        "which no swarm realises, so it overstates the true optimum by the amount in the "
        "table (at most a few parts in ten thousand); the learned tables keep the family "
        "optimum as their reference, so their ratios are conservative by that much. "
        "`fig_certified_policy.png` draws the optimal decision at r_int = 1 with no robot in "
        "PL†: with too few PLs the lost DRs sacrifice themselves, with too many the extra "
        "PLs go back to work, and in between nobody switches.",
    ]
    return lines


def write_readme(out: Path, timings: dict[str, float]) -> None:
    from .learned import EVAL_RUNS

    rows = claims(out)
    cmp_rows = read_csv(out / "compare_meanfield_rint1.csv")
    lines = [
        "# Results",
        "",
        "Every file here is rebuilt from scratch by one command, `sacrifice reproduce` "
        "(`.venv/bin/sacrifice reproduce`), and each CSV's first line records the command, "
        "config, seeds and commit that made it. The PNGs are drawn from the CSVs.",
        "",
        "| file | what it shows |",
        "|---|---|",
        "| `fig4_analytic.csv`, `fig4a.png` | Fig. 4a: eq. 2 over r_int for several fixed N_PL, and the "
        "optimal fixed configuration of eq. 3 (N=30, r_L=0.04/s) |",
        "| `fig4b.png` | Fig. 4b: optimal fixed, individual switching (eq. 6), adaptive switching "
        "with r_MS = 0.01/r_int (eq. 7, tau_p=100 s), and the analytic optimum over all families |",
        "| `certified_optimum.csv`, `fig_certified_policy.png` | the optimum over all "
        "(centralised) policies of the `meanfield` count MDP, certified, beside the family "
        "optimum; the optimal decision over (PLs, lost DRs) at r_int = 1 |",
        "| `fig5_sim.csv`, `fig5a.png` | Fig. 5a: `paper_abm`, fixed modes, basic collaboration; "
        "900 runs over 30 r_int x 30 N_PL/N, with eq. 2 curves |",
        "| `fig5b.png` | Fig. 5b: the same with smart collaboration (every DR is corrected) |",
        "| `fig5c.png` | Fig. 5c: collaborative switching with the adaptive rule, r_MS = 1/r̂ "
        "(alpha=1, all interactions), from each of the 30 initial configurations: mean and range, "
        "with the analytic adaptive curve (eq. 7, r_MS = 1/r_int) |",
        "| `compare_meanfield_rint1.{csv,png}` | `sacrifice compare` at Fig. 4's parameters and "
        "r_int=1/s: analytic optimum and the baselines, analytic and simulated (steady state) |",
        "| `policies/` | the trained MAPPO and IPPO actors (`<algo>_<preset>_rint<r>_seed<s>.pt`) and "
        "their training logs (`.log.csv`), made by `python -m train.sweep` |",
        "| `learned_meanfield.csv`, `learned_paper_abm.csv`, `fig4b_learned.png` | every learned "
        "policy and baseline simulated over the sweep's r_int (steady state, "
        f"{EVAL_RUNS['meanfield']} runs per policy on `meanfield`, {EVAL_RUNS['paper_abm']} on "
        "`paper_abm`), "
        "with the analytic curves: Fig. 4b with the learned points on it |",
        "| `learning_curves.png` | every training log's periodic evaluations: evaluated "
        "steady state / analytic optimum against training frames, per r_int and seed |",
        "| `feedback_search.csv` | the feedback rule's parameters per sweep point, found by "
        "`baselines.feedback.search` on its own seeds, and one rule per preset for all of its "
        "points (r_int `all`, `baselines.feedback.search_all`); `sacrifice reproduce` reads "
        "them back (delete the file to search again) |",
        "| `hardware.csv`, `hardware_runs.csv`, `hardware_break.csv` | paper section 6 on the "
        "cylinder (`sacrifice hardware`): the formation and ten-walker experiments per strategy, "
        "every run's productivity, and the communication break's hysteresis over 10 recorded runs |",
        "| `fig6_formation_modes.png`, `fig7_walkers.png` | paper Figs. 6c-e and 7: robot-mode "
        "time series, trajectories and interaction networks of recorded runs |",
        "| `policies/cylinder10/` | MAPPO trained on `cylinder10` (`python -m train.sweep --preset "
        "cylinder10`) |",
        "| `sensitivity_cylinder10.csv`, `.png` | section 6.2 under other sensing ranges, "
        "detection rates and body radii: the strategies and the interaction structure |",
        "| `benchmark.csv`, `benchmark.png`, `benchmark_references.csv` | the task suite beyond "
        "the paper (`sacrifice benchmark`): every baseline and the learned generalist on every "
        "task, raw and normalised; the references each task is scored against |",
        "| `policies/tasks/`, `benchmark_who_sacrifices.csv` | MAPPO trained on a task of the "
        "suite (`python -m train.sweep --task NAME`), and on heterogeneous tasks each kind of "
        "robot's share of steps as PL |",
        "| `policies/*_individual_seed*`, `dilemma.csv`, `dilemma.png` | the sacrifice dilemma: "
        "MAPPO and IPPO trained with individual rewards (`python -m train.sweep --dilemma`) "
        "against the team reward's runs |",
        "| `pool.csv`, `pool.png` | the size of the pool of PLs where the optimum is a fixed "
        "pool: how much each decentralised rule's wandering pool explains of its gap |",
        "| `lockstep.csv`, `lockstep.png` | `paper_abm` below its crossover: the swarm in "
        "lockstep under individual switching, and the learned tables' 200 s episode against "
        "one of 2,000 s |",
        "| `heldup.csv` | every learned row of the tables evaluated again on runs of another "
        "seed, with the difference in standard errors: which learned numbers hold up |",
        "| `mix.csv`, `mix.png` | `meanfield` near the crossover with a share of the robots "
        "switching individually and the rest keeping a pool: what a swarm split between the "
        "two regimes loses |",
        "| `policies/mappo_meanfield_general_obs_seed*`, "
        "`policies/mappo_meanfield_general_gossip_seed*`, `observations.csv`, "
        "`observations.png` | `meanfield` with the observation columns beyond the paper's "
        "(`observe_corrective`, `tau_memory`): `baselines.RegimeSwitching` and the "
        "generalist trained on them, beside the committed generalist, and the rule and a "
        "generalist cloned from it where robots that meet share their memories "
        "(`memory_gossip`), that generalist also on held-up runs; all of them also at "
        "the `paper_abm` points |",
        "",
        "## Paper vs project (sections 4-5)",
        "",
        "| claim | paper | project | verdict |",
        "|---|---|---|---|",
    ]
    lines += [f"| {c} | {p} | {n} | {v} |" for c, p, n, v in rows]
    lines += [
        "",
        "Notes. Fig. 5 productivities are over the whole 200 s episode, as in the paper. The "
        "simulation's adaptive rule uses each robot's own windowed rate r̂ (about 2 r_int / N for "
        "all interactions), so at the same alpha it switches about N/2 = 15 times faster than the "
        "analytic r_MS = alpha / r_int, which uses the swarm-wide rate; the paper compares the two "
        "as they are, and so do we. Eq. 2 assumes memoryless loss at r_L = 1/tau_L, the "
        "`paper_abm` loss is deterministic.",
        "",
        "## Default comparison (`sacrifice compare`)",
        "",
        "| strategy | analytic | simulated (steady, 95% CI) | analytic / optimum | sim / optimum |",
        "|---|---|---|---|---|",
    ]
    for r in cmp_rows:
        sim = "" if r["sim_steady_mean"] == "nan" else \
            f"{float(r['sim_steady_mean']):.4f} ± {float(r['sim_steady_ci95']):.4f}"
        ratio = "" if r["sim_to_optimum"] == "nan" else f"{float(r['sim_to_optimum']):.3f}"
        lines.append(f"| {r['strategy']} | {float(r['analytic']):.4f} | {sim} | "
                     f"{float(r['analytic_to_optimum']):.3f} | {ratio} |")
    lines += [""] + certified_section(out)
    from .learned import readme_section
    from .scorecard import readme_section as scorecard_section

    score = scorecard_section(out)  # empty until learned tables exist
    lines += [""] + score if score else []
    lines += [""] + readme_section(out)
    from .hardware import readme_section as hardware_section

    lines += [""] + hardware_section(out)
    if (out / "dilemma.csv").exists():  # only once individual-reward policies exist
        from .dilemma import readme_section as dilemma_section

        lines += [""] + dilemma_section(out)
    if (out / "pool.csv").exists():  # only once learned policies exist
        from .pool import readme_section as pool_section

        lines += [""] + pool_section(out)
    if (out / "lockstep.csv").exists():  # only once learned policies exist
        from .lockstep import readme_section as lockstep_section

        lines += [""] + lockstep_section(out)
    if (out / "heldup.csv").exists():  # only once learned policies exist
        from .heldup import readme_section as heldup_section

        lines += [""] + heldup_section(out)
    if (out / "mix.csv").exists():  # not made by --quick
        from .mix import readme_section as mix_section

        lines += [""] + mix_section(out)
    if (out / "observations.csv").exists():  # not made by --quick
        from .observations import readme_section as observations_section

        lines += [""] + observations_section(out)
    if (out / "sensitivity_cylinder10.csv").exists():  # a step added after the others
        from .sensitivity import readme_section as sensitivity_section

        lines += [""] + sensitivity_section(out)
    if (out / "benchmark.csv").exists():  # not made by --quick
        from .benchmark import readme_section as benchmark_section

        lines += [""] + benchmark_section(out)
    lines += ["", f"Built at commit {commit()}; timings on the machine that built it: "
              + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()) + "."]
    write_atomic(out / "README.md", "\n".join(lines) + "\n")


STEPS = ("fig4", "certified", "fig5", "compare", "hardware", "learned", "dilemma", "pool",
         "lockstep", "heldup", "mix", "observations", "benchmark", "sensitivity")


class StepsError(ValueError):
    """``--steps`` asked for something this folder cannot give."""


def reproduce(out: Path, quick: bool = False, steps: Sequence[str] = STEPS,
              ray: str | None = None) -> None:
    """Rebuild ``out``: every step by default, or only ``steps`` (the others' files and
    timings stay as they are; each step's timing is kept in ``timings.json`` as soon as
    it is done, so an interrupted rebuild loses only the step it was in). ``ray`` runs the
    learned-policy evaluation's points as Ray tasks (see :func:`experiments.learned.learned`)."""
    from .compare import compare, write_outputs

    unknown = sorted(set(steps) - set(STEPS))
    if unknown:
        raise StepsError(f"unknown reproduce step(s) {unknown}; valid steps: {list(STEPS)}")
    out.mkdir(parents=True, exist_ok=True)
    saved = out / "timings.json"
    timings = json.loads(saved.read_text()) if saved.exists() and set(steps) != set(STEPS) else {}

    def done(name: str, start: float) -> None:
        timings[name] = time.perf_counter() - start
        write_atomic(saved, json.dumps(timings, indent=1) + "\n")

    if "fig4" in steps:
        start = time.perf_counter()
        fig4(out)
        done("Fig. 4", start)
    if "certified" in steps:
        start = time.perf_counter()
        certified(out, quick=quick)
        done("certified optimum", start)
    if "fig5" in steps:
        start = time.perf_counter()
        fig5(out, quick=quick)
        done("Fig. 5 (2,700 runs)" if not quick else "Fig. 5 (quick)", start)
    if "compare" in steps:
        start = time.perf_counter()
        cfg = make_config("meanfield", r_int=1.0)
        args = argparse.Namespace(preset="meanfield", set=[("r_int", 1.0)], runs=64, seed=0,
                                  alpha=FIG4["alpha"])
        rows = compare(cfg, args.runs, args.seed, alpha=args.alpha, progress=True)
        write_outputs(rows, cfg, args, out)
        done("comparison", start)
    if "hardware" in steps:
        from .hardware import run as hardware

        start = time.perf_counter()
        if quick:
            hardware(out, runs=4, recorded=2, quick_search=True)
        else:
            hardware(out)
        done("section 6 (cylinder)" if not quick else "section 6 (quick)", start)
    if "learned" in steps and list((out / "policies").glob("*.pt")):
        from .learned import learned

        start = time.perf_counter()
        learned(out, ray=ray)
        done("learned policies", start)
    from .learned import INDIVIDUAL_TAG

    if "dilemma" in steps and list((out / "policies").glob(f"*{INDIVIDUAL_TAG}*.pt")):
        from .dilemma import dilemma

        start = time.perf_counter()
        dilemma(out)
        done("sacrifice dilemma", start)
    if "pool" in steps and list((out / "policies").glob("*.pt")) and not quick:
        from .pool import pool

        start = time.perf_counter()
        pool(out)
        done("pool of PLs", start)
    if "lockstep" in steps and list((out / "policies").glob("*.pt")) and not quick:
        from .lockstep import lockstep

        start = time.perf_counter()
        lockstep(out)
        done("lockstep", start)
    if "heldup" in steps and list((out / "policies").glob("*.pt")) and not quick:
        from .heldup import heldup

        start = time.perf_counter()
        heldup(out)
        done("held-up check", start)
    if "mix" in steps and not quick:
        from .mix import mix

        start = time.perf_counter()
        mix(out)
        done("regime mix", start)
    if "observations" in steps and not quick:
        from .observations import observations

        start = time.perf_counter()
        observations(out)
        done("more observations", start)
    if "sensitivity" in steps:
        from .sensitivity import sensitivity

        start = time.perf_counter()
        sensitivity(out, quick=quick)
        done("section 6 geometry" if not quick else "section 6 geometry (quick)", start)
    if "benchmark" in steps and not quick:
        # its references (a feedback search per task) take tens of minutes: --quick, a
        # smoke test, leaves it out; tests/test_benchmark.py runs it on tiny tasks
        from .benchmark import build, references_cached

        start = time.perf_counter()
        cached = references_cached(out)
        build(out)
        # a rebuild from cached references takes minutes where computing them takes tens
        timings.pop("task suite", None)
        timings.pop("task suite (references cached)", None)
        done("task suite (references cached)" if cached else "task suite", start)
    try:
        write_readme(out, timings)
    except FileNotFoundError as err:
        if set(steps) == set(STEPS):
            raise
        raise StepsError(f"--steps {' '.join(steps)}: the README needs the other steps' files "
                         f"too, and {err.filename!r} is missing; run every step once") from None
    total = sum(timings.values())
    print(f"rebuilt {out} in {total:.1f} s (" + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()) + ")")
