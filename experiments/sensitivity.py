"""How paper section 6.2 depends on the geometry this project chose (issue #14, scenario 7).

The ten-walker experiment (preset ``cylinder10``) needs three numbers the paper does not
give: the sensing range, the detection rate of a pair in line of sight and the body radius
that blocks sight. This sweeps each around the project's values (one at a time), and the
sensing range against the detection rate, and reports per setting the collaborative
switching of section 6 (``experiments.hardware``: the adaptive rule on the effective rate,
alpha = 0.01), individual switching, and the interaction structure of the same runs: how
many of the 45 pairs ever interact, how many robots never interact with anyone (the paper's
highlighted run has one such robot, its robot 8) and how often a robot interacts. The
paper's figure is 0.278 +- 0.046 (collaborative) and 0.138 (individual) over 30 runs.

The interactions of the spatial model do not depend on the robots' modes (one uniform per
pair every step, see :class:`sacrifice_env.models.SpatialInteractions`), so a replay of the
evaluation's generator gives exactly the interactions its runs had. The defaults are not
changed by this: it reports, it does not tune.
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import numpy as np
import torch

from sacrifice_env.config import make_config
from sacrifice_env.core import Simulator
from sacrifice_env.evaluate import Summary, evaluate
from sacrifice_env.outputs import commit, csv_text, read_csv, save_figure, write_atomic

from .hardware import ALPHA, PAPER, RUNS, SEED, _adaptive

ONE_AT_A_TIME = {
    "sensing_range": (0.1, 0.15, 0.2, 0.3, 0.5, 0.8),
    "detection_rate": (0.1, 0.25, 0.5, 1.0, 2.0, 4.0),
    "body_radius": (0.0, 0.01, 0.03, 0.05, 0.1),
}
GRID = {"sensing_range": (0.1, 0.15, 0.2, 0.3, 0.5), "detection_rate": (0.25, 0.5, 1.0, 2.0)}
PAPER_COLLABORATIVE = (0.278, 0.046)


def network(cfg, runs: int, seed: int) -> dict:
    """The interactions of :func:`evaluate`'s runs of ``cfg`` with this seed: pairs that
    ever interact, robots that never do, interactions per robot per second."""
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(seed)
    state = sim.init(runs, gen)
    keep = torch.zeros((runs, cfg.N), dtype=torch.bool)
    counts = None
    with torch.inference_mode():
        for _ in range(cfg.n_steps):
            draws = sim.draw(state, gen)
            counts = draws.ev_valid.to(torch.int64) if counts is None else counts + draws.ev_valid
            sim.apply(state, keep, draws, validate=False)
    a, b = draws.ev_a[0], draws.ev_b[0]  # every pair, in a fixed order
    per_robot = torch.zeros((runs, cfg.N), dtype=torch.int64)
    per_robot.index_add_(1, a, counts).index_add_(1, b, counts)
    isolated = (per_robot == 0).sum(dim=1).double()
    return {"pairs_interacting": float((counts > 0).double().sum(dim=1).mean()),
            "isolated_per_run": float(isolated.mean()),
            "runs_with_isolated": float((isolated > 0).double().mean()),
            "interactions_per_robot_s": float(per_robot.double().mean() / cfg.T)}


def setting(fields: dict, runs: int = RUNS, seed: int = SEED) -> dict:
    """One setting: its strategies and its interaction structure."""
    from baselines import IndividualSwitching

    torch.set_num_threads(1)
    cfg = make_config("cylinder10", **fields)
    collab = Summary.of(evaluate(_adaptive(ALPHA), cfg, runs, seed).episode)
    individual = Summary.of(evaluate(IndividualSwitching(), cfg, runs, seed).episode)
    default = make_config("cylinder10")
    return {"sensing_range": cfg.sensing_range, "detection_rate": cfg.detection_rate,
            "body_radius": cfg.body_radius,
            "varied": " ".join(sorted(fields)) or "none (the project's defaults)",
            "default": all(getattr(cfg, f) == getattr(default, f) for f in ONE_AT_A_TIME),
            "collaborative": collab.mean, "collaborative_ci95": collab.ci95,
            "individual": individual.mean, "individual_ci95": individual.ci95,
            "runs": runs, **network(cfg, runs, seed)}


def settings(quick: bool = False) -> list[dict]:
    """The fields of every setting of the sweep: one at a time, then the grid; ``quick``
    keeps each list's ends and the defaults."""
    default = make_config("cylinder10")
    one, grid = ONE_AT_A_TIME, GRID
    if quick:
        one = {k: (v[0], getattr(default, k), v[-1]) for k, v in one.items()}
        grid = {k: (v[0], v[-1]) for k, v in grid.items()}
    out = [{field: value} for field, values in one.items() for value in values]
    out += [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())]
    # one row per geometry: the defaults' values appear in every one-at-a-time list
    unique, seen = [], set()
    for fields in out:
        key = tuple(fields.get(f, getattr(default, f)) for f in ONE_AT_A_TIME)
        if key not in seen:
            seen.add(key)
            unique.append(fields)
    return unique


def sensitivity(out: Path, quick: bool = False, workers: int | None = None) -> list[dict]:
    """Run the sweep; write ``sensitivity_cylinder10.csv`` and ``.png``."""
    import os

    from sacrifice_env.points import run_all

    runs = 4 if quick else RUNS
    start = time.perf_counter()
    points = [(fields, runs, SEED) for fields in settings(quick)]
    rows = run_all(setting, points, what="setting", job="sensitivity",
                   workers=workers or os.cpu_count() or 1, desc="section 6 geometry settings")
    prov = (f"sacrifice reproduce --steps sensitivity: cylinder10, {runs} runs per setting, "
            f"seed {SEED} (the evaluation's placements), collaborative = adaptive rule on the "
            f"effective rate, alpha={ALPHA:g}; {time.perf_counter() - start:.0f} s; "
            f"commit {commit()}")
    write_atomic(out / "sensitivity_cylinder10.csv", csv_text(rows, prov))
    _figure(out, rows)
    return rows


def _figure(out: Path, rows: list[dict]) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=True)
    mean, half = PAPER_COLLABORATIVE
    default = make_config("cylinder10")
    for ax, field in zip(axes, ONE_AT_A_TIME):
        others = [f for f in ONE_AT_A_TIME if f != field]
        sel = sorted((r for r in rows
                      if all(float(r[f]) == getattr(default, f) for f in others)),
                     key=lambda r: float(r[field]))
        x = [float(r[field]) for r in sel]
        for key, label in (("collaborative", "collaborative"), ("individual", "individual")):
            ax.errorbar(x, [float(r[key]) for r in sel],
                        yerr=[float(r[key + "_ci95"]) for r in sel], marker="o", capsize=3,
                        label=label)
        ax.axhspan(mean - half, mean + half, color="grey", alpha=0.25, label="paper, collaborative")
        ax.axhline(float(PAPER[("walkers", "individual")]), color="grey", ls="--",
                   label="paper, individual")
        ax.axvline(getattr(default, field), color="k", lw=0.6, ls=":")
        ax.set_xlabel(field.replace("_", " ") + (" (m)" if field != "detection_rate" else " (1/s)"))
        if field == "body_radius":
            ax.set_xscale("symlog", linthresh=0.01)
        else:
            ax.set_xscale("log")
        # the swept values as the ticks, plainly written
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xticks(x, [f"{v:g}" for v in x], fontsize=8)
    axes[0].set_ylabel("productivity per agent, whole episode")
    axes[0].legend(fontsize=7)
    fig.suptitle("cylinder10: one geometry value at a time (dotted: the project's value)")
    save_figure(fig, out / "sensitivity_cylinder10.png")
    plt.close(fig)


def readme_section(out: Path) -> list[str]:
    """The section-6 sensitivity part of results/README.md."""
    rows = read_csv(out / "sensitivity_cylinder10.csv")
    mean, half = PAPER_COLLABORATIVE
    lines = [
        "## Section 6.2's sensitivity to the geometry (`sensitivity_cylinder10.csv`, `.png`)",
        "",
        "The paper gives no sensing range, detection rate or body radius; this project "
        "chose 0.5 m, 2/s and 0.01 m. Each row varies them (one at a time, then range x "
        "rate), 30 runs each on the evaluation's placements. Pairs: of the 45, how many "
        "interact at least once in a run; isolated: robots that interact with no one in a "
        "run (the paper's highlighted run has one). The paper: collaborative "
        f"{mean} ± {half}, individual {PAPER[('walkers', 'individual')]}.",
        "",
        "| sensing range (m) | detection rate (1/s) | body radius (m) | collaborative | "
        "individual | pairs | isolated a run | runs with one | interactions /robot/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c, ci = float(r["collaborative"]), float(r["collaborative_ci95"])
        cell = f"{c:.3f} ± {ci:.3f}"
        if abs(c - mean) <= half:
            cell = f"**{cell}**"
        lines.append(
            f"| {float(r['sensing_range']):g} | {float(r['detection_rate']):g} | "
            f"{float(r['body_radius']):g} | {cell} | "
            f"{float(r['individual']):.3f} | {float(r['pairs_interacting']):.1f} | "
            f"{float(r['isolated_per_run']):.2f} | {float(r['runs_with_isolated']):.2f} | "
            f"{float(r['interactions_per_robot_s']):.3f} |")
    return lines + ["", "Bold: inside the paper's collaborative interval. The defaults stay: "
                        "a value chosen to match the paper's number would be fitted, not "
                        "measured."]
