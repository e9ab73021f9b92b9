"""The sacrifice dilemma (issue #14, scenario 6): learned policies under individual rewards
against the same algorithms under the team reward.

With ``reward="individual"`` a robot earns only while it is itself a DR that is not lost.
A PL earns nothing, so no robot gains by staying one. A lost DR still gains by switching:
the PL_dagger phase localises it, and it earns again once it is back to DR. The
individually rational rule is therefore individual switching (eq. 6). Below the crossover
(r_int = 0.3 on ``meanfield``) that rule is also the team's optimum, so selfishness should
cost nothing there. Above it (r_int = 3) the optimum keeps a pool of PLs that give up their
work for the others, and selfish robots should fall back to eq. 6's productivity.

For each point of :data:`train.sweep.DILEMMA`, this step evaluates MAPPO and IPPO trained
with each reward. Each training seed is evaluated on the evaluation's protocol
(``experiments.learned``: its runs, seed 7, the steady state of the paper's start), and the
seeds are pooled. It also reports where each swarm's robots spend the steady state (the
fractions in PL and PL_dagger and of lost DRs), which shows whether a pool of PLs formed.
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

from .learned import ALGOS, EVAL_RUNS, EVAL_SEED

PRESET = "meanfield"
REWARDS = ("team", "individual")


def policy_files(policies: Path, algo: str, r_int: float, reward: str) -> list[Path]:
    """The training seeds of ``algo`` at ``r_int`` with ``reward`` in ``policies``."""
    from train.sweep import run_name

    prefix = run_name(algo, PRESET, r_int, 0, reward).removesuffix("0")  # ..._seed
    return sorted(Path(policies).glob(prefix + "*.pt"))


def _row(base: dict, name: str, reward: str, results: list, seeds: list[str]) -> dict:
    pooled = Summary.of(np.concatenate([r.steady for r in results]))
    occupancy = np.mean([r.steady_occupancy for r in results], axis=0)
    return {**base, "policy": name, "reward": reward, "steady_mean": pooled.mean,
            "steady_ci95": pooled.ci95, "to_optimum": pooled.mean / base["optimum"],
            "runs": sum(r.runs for r in results), "training_seeds": " ".join(seeds),
            "seed_means": " ".join(f"{float(np.mean(r.steady)):.4f}" for r in results),
            "frac_pl": float(occupancy[AgentState.PL]),
            "frac_pl_dagger": float(occupancy[AgentState.PL_dagger]),
            "frac_lost": float(occupancy[AgentState.DR_Lost])}


def point(r_int: float, policies: Path, runs: int = EVAL_RUNS[PRESET],
          fields: dict | None = None) -> list[dict]:
    """Every row of one r_int: the references, then each (algorithm, reward) trained;
    ``fields`` overrides the preset's config (tests shorten the episode)."""
    import torch

    from baselines import IndividualSwitching, OptimalFixed
    from train.policy import LearnedPolicy

    torch.set_num_threads(1)
    cfg = make_config(PRESET, r_int=r_int, **(fields or {}))
    opt = analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p)
    base = {"r_int": r_int, "optimum": float(opt.productivity),
            "optimum_strategy": str(opt.strategy),
            "individual_eq6": float(opt.by_strategy["individual"])}
    rows = [_row(base, name, "", [evaluate(policy, cfg, runs, seed=EVAL_SEED)], [])
            for name, policy in (("individual switching", IndividualSwitching()),
                                 ("optimal fixed", OptimalFixed()))]
    for algo in ALGOS:
        for reward in REWARDS:
            files = policy_files(policies, algo, r_int, reward)
            if files:
                results = [evaluate(LearnedPolicy(f), cfg, runs, seed=EVAL_SEED)
                           for f in files]
                seeds = [f.stem.rsplit("_seed", 1)[1] for f in files]
                rows.append(_row(base, algo, reward, results, seeds))
    return rows


def dilemma(out: Path, policies: Path | None = None, runs: int = EVAL_RUNS[PRESET],
            fields: dict | None = None) -> list[dict]:
    """Evaluate every dilemma point; write ``dilemma.csv`` and ``dilemma.png``."""
    from sacrifice_env.points import run_all
    from train.sweep import DILEMMA

    policies = Path(policies) if policies is not None else out / "policies"
    start = time.perf_counter()
    values = run_all(point, [(r, policies, runs, fields) for r in DILEMMA[PRESET]],
                     what="dilemma point", job="dilemma evaluation",
                     workers=os.cpu_count() or 1, desc="dilemma points")
    rows = [row for point_rows in values for row in point_rows]
    prov = (f"sacrifice reproduce (the sacrifice dilemma): preset {PRESET}, r_int in "
            f"{list(DILEMMA[PRESET])}{', fields ' + repr(fields) if fields else ''}, {runs} "
            f"runs per training seed, seed {EVAL_SEED}, "
            f"steady state = last half; fractions of robot-steps in the steady state; "
            f"policies from {policies}; commit {commit()}")
    write_atomic(out / "dilemma.csv", csv_text(rows, prov))
    _figure(out, rows)
    print(f"sacrifice dilemma: {len(rows)} rows in {time.perf_counter() - start:.1f} s")
    return rows


def _figure(out: Path, rows: list[dict]) -> None:
    import matplotlib.pyplot as plt

    points = sorted({float(r["r_int"]) for r in rows})
    fig, axes = plt.subplots(1, len(points), figsize=(4.2 * len(points), 3.6), squeeze=False)
    for ax, r_int in zip(axes[0], points):
        here = [r for r in rows if float(r["r_int"]) == r_int]
        learned = [r for r in here if r["reward"]]
        labels = [f"{r['policy'].upper()}\n{r['reward']}" for r in learned]
        colors = ["tab:blue" if r["reward"] == "team" else "tab:red" for r in learned]
        ax.bar(range(len(learned)), [float(r["steady_mean"]) for r in learned],
               yerr=[float(r["steady_ci95"]) for r in learned], color=colors, capsize=3)
        ax.axhline(float(here[0]["optimum"]), color="k", ls="--", lw=1, label="optimum")
        ax.axhline(float(here[0]["individual_eq6"]), color="tab:gray", ls=":", lw=1.5,
                   label="individual switching (eq. 6)")
        ax.set_xticks(range(len(learned)), labels, fontsize=8)
        ax.set_title(f"meanfield, r_int = {r_int:g}/s")
        ax.set_ylabel("steady productivity")
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("The sacrifice dilemma: team (blue) against individual (red) rewards")
    fig.tight_layout()
    save_figure(fig, out / "dilemma.png")
    plt.close(fig)


def readme_section(out: Path) -> list[str]:
    """The dilemma part of results/README.md."""
    rows = read_csv(out / "dilemma.csv")
    runs = rows[0]["runs"]  # the first row is a reference, one evaluation
    lines = [
        "## The sacrifice dilemma: individual against team rewards (`dilemma.csv`, `.png`)",
        "",
        "MAPPO and IPPO trained with the same recipe, once rewarding every robot with the "
        "swarm's productivity (team) and once with its own (individual; MAPPO's critic then "
        f"reads each robot's observation beside the swarm's mean). Steady state, {runs} runs "
        "per training seed at seed 7, seeds pooled. PL, PL† and lost: the share of robot-steps "
        "in each in the steady state.",
        "",
        "| r_int | policy | reward | productivity | / optimum | seeds | PL | PL† | lost |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {float(r['r_int']):g} | {r['policy']} | {r['reward'] or '-'} | "
            f"{float(r['steady_mean']):.4f} ± {float(r['steady_ci95']):.4f} | "
            f"{float(r['to_optimum']):.3f} | {r['training_seeds'] or '-'} | "
            f"{float(r['frac_pl']):.3f} | {float(r['frac_pl_dagger']):.3f} | "
            f"{float(r['frac_lost']):.3f} |")
    prices = []
    for r_int in sorted({float(r["r_int"]) for r in rows}):
        for algo in ALGOS:
            got = {r["reward"]: float(r["steady_mean"]) for r in rows
                   if float(r["r_int"]) == r_int and r["policy"] == algo}
            if {"team", "individual"} <= set(got):
                prices.append(f"{algo.upper()} at r_int = {r_int:g}: "
                              f"{got['individual'] / got['team']:.3f}")
    if prices:
        lines += ["", "Individual over team productivity (the price of selfishness is one "
                  "minus it): " + "; ".join(prices) + "."]
    return lines
