"""The learned tables on other runs (issue #11): does each committed learned number hold up?

The learned tables (``experiments.learned``) evaluate every committed policy on seed 7.
This step evaluates the same policies again, with as many runs, on ``HELDUP_SEED``, a seed
that no training, search, evaluation or task of this project uses, and sets each pooled
value beside the table's. The two evaluations are independent, so their difference is
measured in its own standard errors: if the table's number is what the policy does, that
z-score is a draw of about N(0, 1), and |z| > 2 in about one row in twenty; a number that
only a lucky seed gave is several standard errors away. Both values are also given as
fractions of the analytic optimum, the ratio the tables and the issue's targets use.

Reads ``learned_<preset>.csv`` (the step ``learned`` must have run) and writes
``heldup.csv``; part of ``sacrifice reproduce``.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
from scipy import stats

from sacrifice_env import analytic
from sacrifice_env.config import make_config
from sacrifice_env.evaluate import Summary, evaluate
from sacrifice_env.outputs import commit, csv_text, read_csv, write_atomic

from .learned import (EVAL_RUNS, EVAL_SEED, PRESETS, event_groups, learned_policy,
                      policy_groups, runs_text)
from .learned import read as read_table

HELDUP_SEED = 101  # not a training (0-2), periodic-evaluation (10,000+), search (1000-1001),
# results (7) or task-suite (2027) seed


def sweep_points() -> tuple[tuple[str, float], ...]:
    """Every (preset, r_int) of the learned tables."""
    from train.sweep import R_INT

    return tuple((preset, r_int) for preset in PRESETS for r_int in R_INT[preset])


def point(preset: str, r_int: float, policies: Path, runs: int | None = None,
          fields: dict | None = None, seed: int = HELDUP_SEED) -> list[dict]:
    """The held-up evaluation of every learned row at one (preset, r_int) on ``seed``:
    ``runs`` per training seed (default: the tables', ``EVAL_RUNS[preset]``); ``fields``
    overrides the preset's config (tests)."""
    import torch

    torch.set_num_threads(1)
    runs = EVAL_RUNS[preset] if runs is None else runs
    cfg = make_config(preset, r_int=r_int, **(fields or {}))
    optimum = float(analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p).productivity)
    rows = []
    groups = policy_groups(preset, r_int, policies) + event_groups(preset, r_int, policies)
    for name, files in groups:
        per_seed = [evaluate(learned_policy(name, f), cfg, runs, seed=seed).steady
                    for f in files]
        pooled = Summary.of(np.concatenate(per_seed))
        rows.append({"preset": preset, "r_int": r_int, "policy": name, "optimum": optimum,
                     "training_seeds": " ".join(f.stem.rsplit("_seed", 1)[1] for f in files),
                     "heldup_mean": pooled.mean, "heldup_ci95": pooled.ci95,
                     "heldup_runs": sum(len(s) for s in per_seed),
                     "heldup_seed_means": " ".join(f"{s.mean():.4f}" for s in per_seed)})
    return rows


def standard_error(ci95: float, runs: int) -> float:
    """The standard error behind a Student-t 95% half-width over ``runs`` runs."""
    return ci95 / float(stats.t.ppf(0.975, runs - 1))


def compare(row: dict, table_row: dict) -> dict:
    """``row`` (held up) with the table's value beside it, their difference and its z."""
    mean, ci, runs = (float(table_row[k]) for k in ("sim_steady_mean", "sim_steady_ci95", "runs"))
    se = math.hypot(standard_error(ci, int(runs)),
                    standard_error(row["heldup_ci95"], row["heldup_runs"]))
    difference = row["heldup_mean"] - mean
    return {**row, "table_mean": mean, "table_ci95": ci, "table_runs": int(runs),
            "difference": difference, "z": difference / se,
            "table_to_optimum": mean / row["optimum"],
            "heldup_to_optimum": row["heldup_mean"] / row["optimum"]}


def heldup(out: Path, policies: Path | None = None, runs: int | None = None,
           fields: dict | None = None,
           points: tuple[tuple[str, float], ...] | None = None,
           seed: int = HELDUP_SEED) -> list[dict]:
    """Evaluate every learned row again on ``seed`` and compare it with the tables in
    ``out``; write ``heldup.csv``."""
    from sacrifice_env.points import run_all

    policies = Path(policies) if policies is not None else out / "policies"
    points = sweep_points() if points is None else points
    tables = {}
    for preset in dict.fromkeys(p for p, _ in points):  # before any evaluation
        path = out / f"learned_{preset}.csv"
        if not path.exists():
            raise FileNotFoundError(f"{path}: the held-up check compares with the learned "
                                    "tables; run the step 'learned' first")
        tables[preset] = read_table(out, preset)
    start = time.perf_counter()
    values = run_all(point, [(p, r, policies, runs, fields, seed) for p, r in points],
                     what="held-up point", job="held-up evaluation",
                     workers=os.cpu_count() or 1, desc="held-up points")
    rows = []
    for (preset, r_int), point_rows in zip(points, values):
        for row in point_rows:
            key = (float(r_int), row["policy"])
            if key not in tables[preset]:
                raise ValueError(f"learned_{preset}.csv has no row {row['policy']!r} at "
                                 f"r_int={r_int:g}; rebuild it (step 'learned') with these "
                                 "policies")
            rows.append(compare(row, tables[preset][key]))
    prov = (f"sacrifice reproduce (the learned tables on other runs): (preset, r_int) in "
            f"{list(points)}{', fields ' + repr(fields) if fields else ''}, "
            f"{runs_text(tables, runs)} runs "
            f"per training seed, seed {seed} against the tables' seed {EVAL_SEED}, "
            f"steady state = last half, seeds pooled; z: the difference over its standard "
            f"error; policies from {policies}; commit {commit()}")
    write_atomic(out / "heldup.csv", csv_text(rows, prov))
    print(f"sacrifice heldup: {len(rows)} rows in {time.perf_counter() - start:.1f} s")
    return rows


def readme_section(out: Path) -> list[str]:
    """The held-up part of results/README.md."""
    rows = read_csv(out / "heldup.csv")
    z = np.array([float(r["z"]) for r in rows])
    per_seed = {r["preset"]: int(r["heldup_runs"]) // len(r["training_seeds"].split())
                for r in rows}
    lines = [
        "## The learned tables on other runs (`heldup.csv`)",
        "",
        f"Every learned row of the tables evaluated again on seed {HELDUP_SEED} (the tables "
        f"use seed {EVAL_SEED}), with as many runs per training seed ("
        + ", ".join(f"{n} on `{p}`" for p, n in per_seed.items()) + "), seeds pooled. "
        "z is the difference over its standard error: about N(0, 1) where the table's "
        f"number is what the policy does. Over the {len(rows)} rows, |z| is at most "
        f"{np.abs(z).max():.2f} and above 2 in {int((np.abs(z) > 2).sum())}. The optimum is "
        "the mean-field family optimum, which simulated rules beat on `paper_abm`; there the "
        "learned tables also give the ratio to the best simulated baseline.",
        "",
        "| preset | r_int | policy | table | held up | difference | z | table / optimum "
        "| held up / optimum |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['preset']} | {float(r['r_int']):g} | {r['policy']} | "
            f"{float(r['table_mean']):.4f} ± {float(r['table_ci95']):.4f} | "
            f"{float(r['heldup_mean']):.4f} ± {float(r['heldup_ci95']):.4f} | "
            f"{float(r['difference']):+.4f} | {float(r['z']):+.2f} | "
            f"{float(r['table_to_optimum']):.3f} | {float(r['heldup_to_optimum']):.3f} |")
    return lines
