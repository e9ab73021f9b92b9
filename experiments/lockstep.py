"""The swarm in lockstep (issue #11): why, on ``paper_abm`` below its crossover, a random
delay beats individual switching in the learned tables, and how much of that is the window.

``paper_abm`` has deterministic loss (a DR is lost exactly tau_L after its last fix) and a
deterministic PL_dagger phase, and the paper's start has every robot a fresh DR. Under
individual switching every robot gets lost at the same moment, relocalises at the same
time, and so forever: the swarm moves in lockstep, productive for tau_L = 3.46 s of every
cycle of about 13.5 s and idle for the rest. The tables' steady state is the mean over the
last half of a T = 200 s episode, so the window 100-200 s holds 7.4 of those cycles, and
what it measures depends on where the cycles fall in it: 7 productive phases of 3.46 s,
0.2422, where the long-run mean is 3.46 / 13.48 = 0.257. A rule that switches after a
random delay (the feedback rule and the adaptive rule switch at a finite rate) spreads the
robots' cycles apart, so its window mean is the long-run mean of its own, slower cycle.

At each ``paper_abm`` point of the training sweep whose analytic optimum is individual
switching, this step evaluates the baselines that compete there (individual switching
every step and on the learned policies' decision grid, the adaptive rule, the feedback
rule) and the per-point MAPPO and IPPO policies twice from the paper's start: with the
paper's T = 200 s, as the learned tables do, and with ``LONG_T`` = 2,000 s, whose steady
window of 1,000 s holds about 74 cycles, so the phase moves the mean by well under 1%. The
fixed configurations (0.06 and 0.15 in the tables, against about 0.25 for the others) and
the generalist (0.86 and 0.65 of the best baseline there) are left out. The figure draws
each policy's productive fraction over time and its steady productivity against the
episode length.

Each row also has the mean over the whole episode, the paper's measure (Fig. 5) and the
one the training reward sums: from the all-DR start the first half of a 200 s episode
holds the lockstep's first, in-phase cycles, which a random delay gives up, so by that
measure the ranking can differ from the steady window's.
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
from sacrifice_env.state import AgentState

from .learned import ALGOS, ALPHA, EVAL_SEED, GRID_ROW

PRESET = "paper_abm"
LONG_T = 2000.0
RUNS = 16  # per policy or training seed: the runs of one rule differ little here
BASELINES = ("individual", GRID_ROW, "adaptive", "feedback")


def lockstep_points() -> tuple[float, ...]:
    """The sweep's ``paper_abm`` rates whose analytic optimum is individual switching."""
    from train.sweep import R_INT

    out = []
    for r_int in R_INT[PRESET]:
        cfg = make_config(PRESET, r_int=r_int)
        if analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p).strategy == "individual":
            out.append(r_int)
    return tuple(out)


def policy_files(policies: Path, algo: str, r_int: float) -> list[Path]:
    """The training seeds of ``algo`` at ``r_int`` on ``paper_abm`` in ``policies``."""
    from train.sweep import run_name

    pattern = run_name(algo, PRESET, r_int, 0).removesuffix("0") + "*.pt"  # ..._seed*
    return sorted(Path(policies).glob(pattern))


def _baselines(cfg, search_cache: str | None) -> dict:
    from baselines import AdaptiveSwitching, IndividualSwitching, OnGrid

    from .learned import feedback_policy, recipe_decision_steps

    steps = recipe_decision_steps(PRESET, cfg.dt)
    return {"individual": IndividualSwitching(),
            GRID_ROW: OnGrid(IndividualSwitching(), steps, GRID_ROW),
            "adaptive": AdaptiveSwitching(alpha=ALPHA[PRESET], rate="all"),
            # the rule searched for the tables (on T = 200 s), read from their cache
            "feedback": feedback_policy(cfg, search_cache).policy}


def steady_by_length(series: np.ndarray, dt: float, lengths: np.ndarray) -> np.ndarray:
    """The steady productivity (the mean productive fraction over the last half) that an
    episode of each length in ``lengths`` would give, from the productive fraction after
    every step of a longer one (``EvalResult.nl_fraction``): an episode's first steps do not
    depend on its length, so a shorter episode is the longer one cut short."""
    total = np.concatenate([[0.0], np.cumsum(series)])
    n = np.rint(np.asarray(lengths) / dt).astype(int)
    if n.max() > len(series) or n.min() < 2:
        raise ValueError(f"lengths must lie in [{2 * dt:g}, {len(series) * dt:g}] s")
    half = n // 2
    return (total[n] - total[half]) / (n - half)


def point(r_int: float, policies: Path, runs: int = RUNS, search_cache: str | None = None,
          fields: dict | None = None, long_T: float = LONG_T) -> tuple[list[dict], dict]:
    """Every row of one r_int, and each policy's productive fraction over the long episode
    (its training seeds averaged); ``fields`` overrides the preset's config (tests)."""
    import torch

    from train.policy import LearnedPolicy

    torch.set_num_threads(1)
    short = make_config(PRESET, r_int=r_int, **(fields or {}))
    long = short.replace(T=long_T)
    groups = {name: ([policy], []) for name, policy in _baselines(short, search_cache).items()}
    for algo in ALGOS:
        files = policy_files(policies, algo, r_int)
        if files:
            groups[algo] = ([LearnedPolicy(f) for f in files],
                            [f.stem.rsplit("_seed", 1)[1] for f in files])
    rows, series = [], {}
    for name, (members, seeds) in groups.items():
        for cfg in (short, long):
            results = [evaluate(p, cfg, runs, seed=EVAL_SEED) for p in members]
            pooled = Summary.of(np.concatenate([r.steady for r in results]))
            whole = Summary.of(np.concatenate([r.episode for r in results]))
            occupancy = np.mean([r.steady_occupancy for r in results], axis=0)
            rows.append({"r_int": r_int, "policy": name, "T": cfg.T,
                         "steady_mean": pooled.mean, "steady_ci95": pooled.ci95,
                         "episode_mean": whole.mean, "episode_ci95": whole.ci95,
                         "runs": sum(r.runs for r in results), "training_seeds": " ".join(seeds),
                         "seed_means": " ".join(f"{r.steady.mean():.4f}" for r in results),
                         "pl_share": float(occupancy[AgentState.PL]),
                         "lost_share": float(occupancy[AgentState.DR_Lost])})
        series[name] = np.mean([r.nl_fraction for r in results], axis=0)
    # the best baseline at each episode length, the tables' reference, by either measure
    for measure, column in (("steady_mean", "to_best_baseline"),
                            ("episode_mean", "episode_to_best_baseline")):
        best = {}
        for row in rows:
            if row["policy"] in BASELINES and row["policy"] != GRID_ROW:
                best[row["T"]] = max(best.get(row["T"], 0.0), row[measure])
        for row in rows:
            row[column] = row[measure] / best[row["T"]]
    return rows, series


def lockstep(out: Path, policies: Path | None = None, runs: int = RUNS,
             fields: dict | None = None, points: tuple[float, ...] | None = None,
             long_T: float = LONG_T) -> list[dict]:
    """Evaluate every lockstep point; write ``lockstep.csv`` and ``lockstep.png``."""
    from sacrifice_env.points import run_all

    policies = Path(policies) if policies is not None else out / "policies"
    points = lockstep_points() if points is None else points
    cache = out / "feedback_search.csv"
    cache = str(cache) if cache.exists() else None
    start = time.perf_counter()
    values = run_all(point, [(r, policies, runs, cache, fields, long_T) for r in points],
                     what="lockstep point", job="lockstep evaluation",
                     workers=os.cpu_count() or 1, desc="lockstep points")
    rows = [row for point_rows, _ in values for row in point_rows]
    cfg = make_config(PRESET, **(fields or {}))
    prov = (f"sacrifice reproduce (the swarm in lockstep): preset {PRESET}, r_int in "
            f"{list(points)}{', fields ' + repr(fields) if fields else ''}, T = {cfg.T:g} s "
            f"(the learned tables') and {long_T:g} s, {runs} runs per policy or training seed, "
            f"seed {EVAL_SEED}, the paper's start, steady state = last half, episode = the "
            f"whole episode; to_best_baseline (steady) and episode_to_best_baseline: against "
            f"the best of individual, adaptive and feedback at the same T; policies "
            f"from {policies}; commit {commit()}")
    write_atomic(out / "lockstep.csv", csv_text(rows, prov))
    _figure(out, points, [s for _, s in values], cfg)
    print(f"sacrifice lockstep: {len(rows)} rows in {time.perf_counter() - start:.1f} s")
    return rows


COLORS = {"individual": "k", GRID_ROW: "tab:gray", "adaptive": "tab:brown",
          "feedback": "tab:green", "mappo": "tab:blue", "ippo": "tab:orange"}


def _figure(out: Path, points, series: list[dict], cfg) -> None:
    """Per point: the productive fraction over the first 300 s (the tables' window
    shaded), and the steady productivity against the episode length."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(points), 2, figsize=(11, 3.4 * len(points)), squeeze=False)
    for (left, right), r_int, by_policy in zip(axes, points, series):
        for name, values in by_policy.items():
            t = np.arange(1, len(values) + 1) * cfg.dt
            shown = t <= min(1.5 * cfg.T, t[-1])
            left.plot(t[shown], values[shown], lw=0.8, color=COLORS.get(name, "tab:red"))
            lengths = np.arange(max(cfg.T / 2, 4 * cfg.dt), t[-1] + cfg.dt / 2, cfg.dt * 10)
            right.plot(lengths, steady_by_length(values, cfg.dt, lengths), lw=1,
                       color=COLORS.get(name, "tab:red"), label=name)
        left.axvspan(cfg.T / 2, cfg.T, color="tab:gray", alpha=0.15, lw=0,
                     label="the tables' steady window")
        left.set_xlabel("time (s)")
        left.set_ylabel("fraction of robots productive")
        left.set_title(f"paper_abm, r_int = {r_int:g}/s, from the paper's start")
        right.axvline(cfg.T, color="tab:gray", ls=":", lw=1)
        eq6 = analytic.individual_switching_productivity(cfg.r_L, cfg.tau_p)
        right.axhline(eq6, color="k", ls="--", lw=0.8, label="eq. 6")
        right.set_xscale("log")
        right.set_xlabel("episode length T (s); steady state = its last half")
        right.set_ylabel("steady productivity")
        right.set_title(f"r_int = {r_int:g}/s: the steady state against T (T = {cfg.T:g} dotted)")
        right.legend(fontsize=7, loc="lower right")
    axes[0][0].legend(fontsize=7, loc="upper right", framealpha=0.9)  # the window; colours right
    fig.tight_layout()
    save_figure(fig, out / "lockstep.png")
    plt.close(fig)


def readme_section(out: Path) -> list[str]:
    """The lockstep part of results/README.md."""
    rows = read_csv(out / "lockstep.csv")
    lengths = sorted({float(r["T"]) for r in rows})
    runs = next(r["runs"] for r in rows if r["policy"] == "individual")
    lines = [
        "## The swarm in lockstep (`lockstep.csv`, `lockstep.png`)",
        "",
        "On `paper_abm` below the crossover, loss and relocalisation are deterministic, so "
        "from the paper's all-DR start individual switching keeps every robot in step: all "
        "productive for tau_L = 3.46 s, then all idle, in cycles of about 13.5 s. The "
        "tables' window (the last half of T = 200 s) holds 7.4 cycles and catches 7 "
        "productive phases. A rule that switches at a finite rate spreads the cycles apart. "
        "Each policy from the paper's start with T = "
        + " s and T = ".join(f"{t:g}" for t in lengths) + " s (steady state: the last "
        f"half), {runs} runs per policy or training seed, seed {EVAL_SEED}, seeds pooled; "
        "\"/ best\" is against the best of individual switching, the adaptive rule and the "
        "feedback rule at the same T; \"whole\" is the mean over the whole episode of "
        f"T = {lengths[0]:g} s, the paper's measure (Fig. 5) and what the training reward "
        "sums, against the best baseline by that measure; PL and lost are shares of "
        "robot-steps over the longer episode's steady state.",
        "",
        "| r_int | policy | " + " | ".join(f"T = {t:g} s | / best" for t in lengths)
        + f" | whole, T = {lengths[0]:g} s | / best | PL | lost |",
        "|---|---|" + "---|---|" * (len(lengths) + 1) + "---|---|",
    ]
    keyed = {(float(r["r_int"]), r["policy"], float(r["T"])): r for r in rows}
    for r_int in sorted({float(r["r_int"]) for r in rows}):
        names = [r["policy"] for r in rows if float(r["r_int"]) == r_int
                 and float(r["T"]) == lengths[0]]
        for name in names:
            cells = [keyed[(r_int, name, t)] for t in lengths]
            text = " | ".join(f"{float(c['steady_mean']):.4f} ± {float(c['steady_ci95']):.4f} | "
                              f"{float(c['to_best_baseline']):.3f}" for c in cells)
            first, last = cells[0], cells[-1]
            whole = (f"{float(first['episode_mean']):.4f} ± {float(first['episode_ci95']):.4f}"
                     f" | {float(first['episode_to_best_baseline']):.3f}")
            lines.append(f"| {r_int:g} | {name} | {text} | {whole} | "
                         f"{float(last['pl_share']):.4f} | {float(last['lost_share']):.4f} |")
    return lines
