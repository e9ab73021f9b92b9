"""Two regimes in one swarm (issue #11): what a rule that does not know r_int pays near the
crossover.

On `meanfield` the optimum is individual switching below r_int of about 0.75 and a fixed
pool of PLs above it. A rule that, like the generalist, the one-rule feedback and the
paper's adaptive rule, does not know r_int has to read the regime from its own windowed
rates. At 2 r_int / N meetings a second over the 200 s window a robot counts about 6.7
meetings at r_int = 0.5 and 13.3 at 1, Poisson-spread, so near the crossover some robots
read one regime and some the other.

This step prices that split with it fixed by hand (:class:`baselines.Mixture`): at each
point near the crossover, a share of the robots switches individually (a lost DR at once, a
PL back at once) and the rest keep a pool with the feedback rule searched at r_int = 1, the
nearest point whose optimum is a pool. Each share is simulated on the learned tables'
protocol (seed ``EVAL_SEED``, the steady state of the paper's start), and the CSV records
the productivity as a fraction of the optimum beside the straight line between the two
unmixed swarms, with the mean number of PLs, of robots in PL_dagger and of lost DRs.

Where the meanfield generalist's policies are committed, each of its training seeds is
simulated at the same points the same way (rows with policy ``generalist``, no share), so
that its PLs and robots in PL_dagger can be set beside the mixed swarms'.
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

from .learned import EVAL_SEED, GENERALIST, GENERALIST_GLOB, feedback_parameters

POINTS = (0.5, 0.7, 1.0)  # meanfield r_int of the training sweep around the crossover
SHARES = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0)  # of the robots switching individually
RUNS = 256  # per (r_int, share): a 95% interval of about 0.0025 on a mean of 0.2
POOL_AT = 1.0  # the pool rule's r_int: its per-point feedback rule


def pool_rule(cache: str | None, fields: dict | None = None):
    """The feedback rule of the learned tables at r_int = ``POOL_AT`` (read from ``cache``,
    else searched as the tables do)."""
    from .learned import feedback_policy

    cfg = make_config("meanfield", r_int=POOL_AT, **(fields or {}))
    return feedback_policy(cfg, cache).policy


def point(r_int: float, pool: tuple[float, float, float], runs: int,
          shares: tuple[float, ...], fields: dict | None = None) -> list[dict]:
    """The rows of one r_int: one per share, ``pool`` the feedback rule's (switch_rate,
    dr_below, pl_below)."""
    import torch

    from baselines import FeedbackSwitching, IndividualSwitching, Mixture

    torch.set_num_threads(1)
    cfg = make_config("meanfield", r_int=r_int, **(fields or {}))
    optimum = analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p)
    rows = []
    for share in shares:
        mixed = Mixture(IndividualSwitching(), FeedbackSwitching(*pool), share)
        rows.append(_row(evaluate(mixed, cfg, runs, seed=EVAL_SEED), optimum,
                         policy="mixture", share_individual=share))
    ends = {r["share_individual"]: r["over_optimum"] for r in rows}
    for r in rows:  # what the swarm would give if the two kinds of robot did not interact
        x = r["share_individual"]
        r["straight_line"] = (1 - x) * ends[0.0] + x * ends[1.0]
    return rows


def generalist_point(r_int: float, files: list[Path], runs: int,
                     fields: dict | None = None) -> list[dict]:
    """One row per generalist policy file (training seed) at ``r_int``."""
    import torch

    from train.policy import LearnedPolicy

    torch.set_num_threads(1)
    cfg = make_config("meanfield", r_int=r_int, **(fields or {}))
    optimum = analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p)
    return [_row(evaluate(LearnedPolicy(f), cfg, runs, seed=EVAL_SEED), optimum,
                 policy=GENERALIST, training_seed=f.stem.rsplit("_seed", 1)[1])
            for f in files]


def _row(result, optimum, policy: str, **labels) -> dict:
    """A row of ``mix.csv`` from one evaluation; ``labels``: its share or training seed."""
    steady = Summary.of(result.steady)
    # AgentState order: DR not lost, DR lost, PL_dagger, PL
    robots = result.steady_occupancy * result.config.N
    row = {"policy": policy, "share_individual": float("nan"), "training_seed": "",
           "r_int": result.config.r_int, "optimum": optimum.productivity,
           "optimum_strategy": optimum.strategy, "steady_mean": steady.mean,
           "steady_std": steady.std, "steady_ci95": steady.ci95,
           "over_optimum": steady.mean / optimum.productivity, "pl": float(robots[3]),
           "pl_dagger": float(robots[2]), "lost_dr": float(robots[1]),
           "runs": result.runs, "straight_line": float("nan")}
    row.update(labels)
    return row


def mix(out: Path, runs: int = RUNS, shares: tuple[float, ...] = SHARES,
        points: tuple[float, ...] = POINTS, fields: dict | None = None,
        pool: tuple[float, float, float] | None = None,
        policies: Path | None = None) -> list[dict]:
    """Every (r_int, share), and every generalist seed in ``policies`` (default
    ``out / "policies"``) at every r_int; write ``mix.csv`` and ``mix.png``. ``pool``
    replaces the cached feedback rule's parameters, ``fields`` the preset's config
    (tests)."""
    from baselines import FeedbackSwitching
    from baselines.mixture import check_share
    from sacrifice_env.points import run_all

    # every argument checked before anything is searched, simulated or written
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise ValueError(f"runs={runs!r} out of range: must be an int >= 1")
    shares = tuple(check_share(s) for s in shares)
    if 0.0 not in shares or 1.0 not in shares:
        raise ValueError(f"shares={shares!r}: must include 0 and 1, the two unmixed swarms")
    for r_int in points:
        make_config("meanfield", r_int=r_int, **(fields or {}))
    if pool is None:
        cache = out / "feedback_search.csv"
        rule = pool_rule(str(cache) if cache.exists() else None, fields)
        pool = (rule.switch_rate, rule.dr_below, rule.pl_below)
    text = feedback_parameters(FeedbackSwitching(*pool))
    start = time.perf_counter()
    files = sorted(Path(policies if policies is not None else out / "policies")
                   .glob(GENERALIST_GLOB))
    jobs = [(point, (r, pool, runs, shares, fields)) for r in points]
    if files:
        jobs += [(generalist_point, (r, files, runs, fields)) for r in points]
    values = run_all(_job, jobs, what="mix point", job="regime mix",
                     workers=os.cpu_count() or 1, desc="mix points")
    rows = [row for point_rows in values for row in point_rows]
    prov = (f"sacrifice reproduce (two regimes in one swarm): meanfield"
            f"{', fields ' + repr(fields) if fields else ''}, r_int in {list(points)}, a share "
            f"of the robots switching individually (baselines.Mixture), the rest the feedback "
            f"rule of r_int {POOL_AT:g} ({text}), shares {list(shares)}, {runs} runs each, "
            f"seed {EVAL_SEED}, steady state = last half; pl, pl_dagger, lost_dr: mean robots "
            f"in each; straight_line: the unmixed swarms' ratios interpolated; generalist rows: "
            f"{len(files)} policies ({GENERALIST_GLOB}), one row a training seed; commit "
            f"{commit()}")
    write_atomic(out / "mix.csv", csv_text(rows, prov))
    _figure(out, rows)
    print(f"sacrifice mix: {len(rows)} rows in {time.perf_counter() - start:.1f} s")
    return rows


def _job(fn, args):
    """One worker's job: ``fn(*args)`` (a mixture point or a generalist point)."""
    return fn(*args)


def _mixed(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r["policy"] == "mixture"]


def _figure(out: Path, rows: list[dict]) -> None:
    import matplotlib.pyplot as plt

    rows = _mixed(rows)
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for i, r_int in enumerate(sorted({float(r["r_int"]) for r in rows})):
        here = sorted((r for r in rows if float(r["r_int"]) == r_int),
                      key=lambda r: float(r["share_individual"]))
        x = [float(r["share_individual"]) for r in here]
        color = f"C{i}"
        left.plot(x, [float(r["over_optimum"]) for r in here], "o-", color=color,
                  label=f"r_int = {r_int:g}/s")
        left.plot(x, [float(r["straight_line"]) for r in here], ":", color=color)
        right.plot(x, [float(r["pl"]) for r in here], "o-", color=color,
                   label=f"PL, r_int = {r_int:g}/s")
        right.plot(x, [float(r["pl_dagger"]) for r in here], "s--", color=color,
                   label=f"PL_dagger, r_int = {r_int:g}/s")
    left.set_xlabel("share of robots switching individually")
    left.set_ylabel("steady productivity / optimum")
    left.set_title("the mixed swarm (dotted: the straight line between its ends)")
    left.legend(fontsize=8)
    right.set_xlabel("share of robots switching individually")
    right.set_ylabel("robots (steady mean)")
    right.set_title("PLs and robots in PL_dagger")
    right.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    save_figure(fig, out / "mix.png")
    plt.close(fig)


def readme_section(out: Path) -> list[str]:
    """The regime-mix part of results/README.md."""
    every = read_csv(out / "mix.csv")
    rows, learned = _mixed(every), [r for r in every if r["policy"] == GENERALIST]
    runs = rows[0]["runs"]
    lines = [
        "## Two regimes in one swarm (`mix.csv`, `mix.png`)",
        "",
        "Near the crossover a rule that does not know r_int reads the regime from its own "
        "windowed rate, so some robots switch individually while others keep a pool. Here "
        "the split is fixed by hand (`baselines.Mixture`): a share of the robots switches "
        f"individually, the rest follow the feedback rule searched at r_int = {POOL_AT:g} "
        f"(`meanfield`, {runs} runs per share, seed {EVAL_SEED}, steady state). \"straight "
        "line\" is what the swarm would give if its two kinds of robot did not affect each "
        "other: the unmixed swarms' ratios, interpolated.",
        "",
        "| r_int | share individual | productivity | / optimum | straight line | PLs | "
        "PL_dagger | lost DRs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {float(r['r_int']):g} | {float(r['share_individual']):g} | "
            f"{float(r['steady_mean']):.4f} ± {float(r['steady_ci95']):.4f} | "
            f"{float(r['over_optimum']):.3f} | {float(r['straight_line']):.3f} | "
            f"{float(r['pl']):.2f} | {float(r['pl_dagger']):.2f} | {float(r['lost_dr']):.2f} |")
    lines += ["", _summary(rows)]
    if learned:
        lines += [
            "",
            "The generalist (MAPPO trained over r_int in [0.01, 100]), each training seed "
            "alone at the same points, the same runs and seed: where its PLs and robots in "
            "PL_dagger sit against the mixed swarms'.",
            "",
            "| r_int | training seed | productivity | / optimum | PLs | PL_dagger | lost DRs |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in learned:
            lines.append(
                f"| {float(r['r_int']):g} | {r['training_seed']} | "
                f"{float(r['steady_mean']):.4f} ± {float(r['steady_ci95']):.4f} | "
                f"{float(r['over_optimum']):.3f} | {float(r['pl']):.2f} | "
                f"{float(r['pl_dagger']):.2f} | {float(r['lost_dr']):.2f} |")
    return lines


def _summary(rows: list[dict]) -> str:
    """The table's lesson in numbers: how often and by how much the mixed swarm falls below
    the straight line, and at the pool point what the first share of individual switchers
    does to the pool."""
    inner = [r for r in rows if 0.0 < float(r["share_individual"]) < 1.0]
    if not inner:
        return ""
    gap = lambda r: float(r["over_optimum"]) - float(r["straight_line"])  # noqa: E731
    under = sum(gap(r) < 0 for r in inner)
    worst = min(inner, key=gap)
    text = (f"The mixed swarm is below the straight line at {under} of {len(inner)} (r_int, "
            f"share) pairs between the unmixed ends.")
    if under:
        text += (f" The largest shortfall is at r_int = {float(worst['r_int']):g} with a share "
                 f"of {float(worst['share_individual']):g}: {float(worst['over_optimum']):.3f} "
                 f"of the optimum against {float(worst['straight_line']):.3f}.")
    at = sorted((r for r in rows if float(r["r_int"]) == POOL_AT),
                key=lambda r: float(r["share_individual"]))
    if len(at) >= 2:
        none, some = at[0], at[1]
        text += (f" At r_int = {POOL_AT:g}, a share of {float(some['share_individual']):g} "
                 f"takes the swarm from {float(none['over_optimum']):.3f} to "
                 f"{float(some['over_optimum']):.3f}; the robots in PL_dagger go from "
                 f"{float(none['pl_dagger']):.2f} to {float(some['pl_dagger']):.2f}, the PLs "
                 f"from {float(none['pl']):.2f} to {float(some['pl']):.2f} and the lost DRs "
                 f"from {float(none['lost_dr']):.2f} to {float(some['lost_dr']):.2f}.")
        if float(some["pl"]) < float(none["pl"]) and \
                float(some["pl_dagger"]) > float(none["pl_dagger"]):
            text += (" A DR's effective rate counts its meetings with robots in PL_dagger, "
                     "which cannot correct it, so the pool's lost DRs take the switchers "
                     "for PLs and fewer of them become PLs.")
    return text
