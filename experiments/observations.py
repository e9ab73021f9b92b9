"""More observations (issue #11): what a rule and a policy that do not know r_int reach when
each robot also sees its meetings with PLs alone and a long view of its interaction rate.

On the paper's observations every rule that reads the regime from its 200 s window, and the
generalist, stays near 0.8 of the optimum somewhere around the crossover (``mix.csv`` shows
why). The two options beyond the paper's columns (``observe_corrective``, ``tau_memory``)
leave the dynamics as they are and add what those rules lacked. At every ``meanfield``
point of the training sweep, on the config with both options (``FIELDS``), this step
simulates, on the learned tables' protocol (seed ``EVAL_SEED``, the steady state of the
paper's start):

- ``regime``: :class:`baselines.RegimeSwitching`, hedged individual switching below the
  crossover and the tables' searched feedback rules of r_int 1, 3 and 100 above it. Its
  crossover is the geometric midpoint of the sweep's points 0.7 and 1, between which eq. 3's
  fixed pool overtakes individual switching; nothing is searched for it;
- ``generalist``: the committed generalist's seeds, which read the paper's columns only (the
  same runs as on the paper's config, since the options change no dynamics);
- ``generalist_obs``: the generalist trained on the config with both options
  (``python -m train.sweep --generalist``), where its policies are committed;
- ``regime_gossip``: ``regime`` again on the config with ``memory_gossip=True`` as well
  (``GOSSIP``), where robots that meet share their memories, so that a swarm pools its
  robots' estimates of r_int instead of each robot reading its own;
- ``generalist_gossip``: the generalist trained on that config (gossip too), its actor
  first fit to ``regime`` by behaviour cloning (``train.sweep``'s ``GENERALIST_GOSSIP``),
  evaluated on it, where its policies are committed. It is also evaluated on the held-up
  seed of ``experiments.heldup`` (``HELDUP_SEED``), with ``HELDUP_RUNS`` runs a training
  seed, the check every committed learned number gets (``heldup.csv`` covers the learned
  tables' policies only).

The same five are also evaluated at the learned tables' ``paper_abm`` points (``ABM``),
with the tables' runs there (``ABM_RUNS``, on both seeds), as fractions of the mean-field
optimum, for the generalist's target on both presets. Nothing is retrained
for it: the rule and the policies are ``meanfield``'s, whose r_int, thresholds and memory
(``tau_memory``, longer than ``paper_abm``'s 200 s episode, where it is the mean of the rate
so far) are in seconds, while ``paper_abm``'s tau_p is a tenth of ``meanfield``'s.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from sacrifice_env import analytic
from sacrifice_env.config import make_config
from sacrifice_env.evaluate import Summary, evaluate
from sacrifice_env.outputs import commit, csv_text, read_csv, save_figure, write_atomic

from .heldup import HELDUP_SEED
from .learned import (EVAL_RUNS, EVAL_SEED, GENERALIST, GENERALIST_GLOB, feedback_parameters,
                      recipe_decision_steps)

FIELDS = {"observe_corrective": True, "tau_memory": 500.0}  # train.sweep's GENERALIST_OBS
POOLS = (1.0, 3.0, 100.0)  # the sweep's points whose optimum is a pool of PLs
CROSSOVER = math.sqrt(0.7 * 1.0)
RUNS = 256  # per policy (per training seed) and r_int
HELDUP_RUNS = 512  # the held-up runs of generalist_gossip, as heldup.csv has on meanfield
GENERALIST_OBS = "generalist_obs"
GENERALIST_OBS_GLOB = "mappo_meanfield_general_obs_seed*.pt"
REGIME_GOSSIP = "regime_gossip"
GOSSIP = {"memory_gossip": True}  # on top of the step's fields, for REGIME_GOSSIP
GENERALIST_GOSSIP = "generalist_gossip"  # evaluated on the config with GOSSIP
GENERALIST_GOSSIP_GLOB = "mappo_meanfield_general_gossip_seed*.pt"
POLICIES = ("regime", GENERALIST, GENERALIST_OBS, REGIME_GOSSIP, GENERALIST_GOSSIP)
ABM = "paper_abm"
ABM_RUNS = EVAL_RUNS[ABM]  # the learned tables' runs there, as heldup.csv has too


def _points(preset: str = "meanfield") -> tuple[float, ...]:
    from train.sweep import R_INT

    return R_INT[preset]


def pool_rules(cache: str | None) -> dict:
    """The learned tables' feedback rules at ``POOLS`` (read from ``cache``, else searched
    as the tables do), on the paper's config: the searches are of the paper's columns."""
    from .learned import feedback_policy

    return {r: feedback_policy(make_config("meanfield", r_int=r), cache).policy for r in POOLS}


def _row(result, optimum, policy: str, training_seed: str = "", seed: int = EVAL_SEED) -> dict:
    steady = Summary.of(result.steady)
    robots = result.steady_occupancy * result.config.N  # AgentState order
    return {"preset": result.config.preset, "policy": policy, "training_seed": training_seed,
            "seed": seed, "r_int": result.config.r_int,
            "optimum": optimum.productivity, "optimum_strategy": optimum.strategy,
            "steady_mean": steady.mean, "steady_std": steady.std, "steady_ci95": steady.ci95,
            "over_optimum": steady.mean / optimum.productivity, "pl": float(robots[3]),
            "pl_dagger": float(robots[2]), "lost_dr": float(robots[1]), "runs": result.runs}


def point(r_int: float, pools: dict, files: dict, runs: int, fields: dict,
          heldup_runs: int = HELDUP_RUNS, preset: str = "meanfield") -> list[dict]:
    """Every policy's rows at one r_int of ``preset``; ``pools`` {r_int: (switch_rate,
    dr_below, pl_below)}, ``files`` {policy: [policy files]}; ``generalist_gossip`` also on
    ``heldup_runs`` runs of ``HELDUP_SEED``."""
    import torch

    from baselines import FeedbackSwitching, RegimeSwitching
    from train.policy import LearnedPolicy

    torch.set_num_threads(1)
    cfg = make_config(preset, r_int=r_int, **fields)
    optimum = analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p)
    rule = RegimeSwitching({r: FeedbackSwitching(*p) for r, p in pools.items()}, CROSSOVER)
    shared = cfg.replace(**GOSSIP)
    rows = [_row(evaluate(rule, cfg, runs, seed=EVAL_SEED), optimum, "regime")]
    for policy, paths in files.items():
        on = shared if policy == GENERALIST_GOSSIP else cfg
        rows += [_row(evaluate(LearnedPolicy(f), on, runs, seed=EVAL_SEED), optimum, policy,
                      Path(f).stem.rsplit("_seed", 1)[1]) for f in paths]
    rows.append(_row(evaluate(rule, shared, runs, seed=EVAL_SEED), optimum, REGIME_GOSSIP))
    rows += [_row(evaluate(LearnedPolicy(f), shared, heldup_runs, seed=HELDUP_SEED), optimum,
                  GENERALIST_GOSSIP, Path(f).stem.rsplit("_seed", 1)[1], HELDUP_SEED)
             for f in files.get(GENERALIST_GOSSIP, [])]
    return rows


def observations(out: Path, runs: int = RUNS, points: tuple[float, ...] | None = None,
                 fields: dict | None = None, policies: Path | None = None,
                 pools: dict | None = None, heldup_runs: int = HELDUP_RUNS,
                 abm_points: tuple[float, ...] | None = None,
                 abm_runs: int = ABM_RUNS) -> list[dict]:
    """Every policy at every point (``points`` of ``meanfield``, ``abm_points`` of
    ``paper_abm`` with ``abm_runs`` runs on both seeds); write ``observations.csv`` and
    ``observations.png``. ``fields`` replaces ``FIELDS`` on top of the preset, ``pools``
    ({r_int: (switch_rate, dr_below, pl_below)}) the cached feedback rules (tests);
    ``policies`` is the folder of the learned policies (default ``out / "policies"``)."""
    from baselines import FeedbackSwitching, RegimeSwitching
    from sacrifice_env.points import run_all

    for name, value in (("runs", runs), ("heldup_runs", heldup_runs), ("abm_runs", abm_runs)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name}={value!r} out of range: must be an int >= 1")
    fields = dict(FIELDS if fields is None else fields)
    points = tuple(_points() if points is None else points)
    abm_points = tuple(_points(ABM) if abm_points is None else abm_points)
    for preset, rates in (("meanfield", points), (ABM, abm_points)):
        for r_int in rates:  # every point's config checked before anything runs
            make_config(preset, r_int=r_int, **fields, **GOSSIP)
    if pools is None:
        cache = out / "feedback_search.csv"
        rules = pool_rules(str(cache) if cache.exists() else None)
        pools = {r: (p.switch_rate, p.dr_below, p.pl_below) for r, p in rules.items()}
    rules = {r: FeedbackSwitching(*p) for r, p in pools.items()}
    RegimeSwitching(rules, CROSSOVER)  # checks the pools' r_int before anything runs
    folder = Path(policies if policies is not None else out / "policies")
    files = {GENERALIST: sorted(map(str, folder.glob(GENERALIST_GLOB))),
             GENERALIST_OBS: sorted(map(str, folder.glob(GENERALIST_OBS_GLOB))),
             GENERALIST_GOSSIP: sorted(map(str, folder.glob(GENERALIST_GOSSIP_GLOB)))}
    files = {k: v for k, v in files.items() if v}
    start = time.perf_counter()
    jobs = [(r, pools, files, runs, fields, heldup_runs) for r in points]
    jobs += [(r, pools, files, abm_runs, fields, abm_runs, ABM) for r in abm_points]
    values = run_all(point, jobs, what="observations point", job="more observations",
                     workers=os.cpu_count() or 1, desc="observation points")
    rows = [row for rows in values for row in rows]
    pool_text = "; ".join(f"r_int {r:g}: {feedback_parameters(rule)}"
                          for r, rule in sorted(rules.items()))
    prov = (f"sacrifice reproduce (more observations): meanfield with {fields}, r_int in "
            f"{list(points)}, and {ABM} with them at r_int in {list(abm_points)} "
            f"({abm_runs} runs on both seeds, over the mean-field optimum); "
            f"regime = baselines.RegimeSwitching, crossover {CROSSOVER:.4f}, "
            f"pools {pool_text}; {REGIME_GOSSIP} = regime with {GOSSIP} too; "
            f"{GENERALIST}: {GENERALIST_GLOB}, {GENERALIST_OBS}: "
            f"{GENERALIST_OBS_GLOB}, {GENERALIST_GOSSIP} (on the config with {GOSSIP}): "
            f"{GENERALIST_GOSSIP_GLOB} ({sum(map(len, files.values()))} policy files), one row a "
            f"training seed; {runs} runs each, seed {EVAL_SEED} (column seed), and "
            f"{GENERALIST_GOSSIP} again on {heldup_runs} runs a training seed, seed "
            f"{HELDUP_SEED}; steady state = last half; "
            f"pl, pl_dagger, lost_dr: mean robots in each; commit {commit()}")
    write_atomic(out / "observations.csv", csv_text(rows, prov))
    _figure(out, rows)
    print(f"sacrifice observations: {len(rows)} rows in {time.perf_counter() - start:.1f} s")
    return rows


def pooled(rows: list[dict], seed: int = EVAL_SEED, preset: str = "meanfield") -> dict:
    """{(policy, r_int): (mean ratio to the optimum, its 95% half-width)} over a policy's
    training seeds (equal runs each, so the mean of their means), on the rows of ``preset``
    evaluated on ``seed``."""
    groups: dict = {}
    for r in rows:
        if int(r["seed"]) == seed and r["preset"] == preset:
            groups.setdefault((r["policy"], float(r["r_int"])), []).append(r)
    out = {}
    for key, group in groups.items():
        optimum = float(group[0]["optimum"])
        mean = sum(float(r["steady_mean"]) for r in group) / len(group)
        half = math.sqrt(sum(float(r["steady_ci95"]) ** 2 for r in group)) / len(group)
        out[key] = (mean / optimum, half / optimum)
    return out


def _over_optimum(row: dict) -> tuple[float, float]:
    """A learned-table row's simulated mean and 95% half-width as fractions of its optimum
    (the same optimum as this step's rows of that point)."""
    optimum = float(row["optimum"])
    return float(row["sim_steady_mean"]) / optimum, float(row["sim_steady_ci95"]) / optimum


def _learned(out: Path, preset: str) -> dict | None:
    """``learned_<preset>.csv`` as :func:`experiments.learned.read` gives it; None where
    the learned tables are not built."""
    from .learned import read

    return read(out, preset) if (out / f"learned_{preset}.csv").exists() else None


def _figure(out: Path, rows: list[dict]) -> None:
    import matplotlib.pyplot as plt

    tables = {preset: pooled(rows, preset=preset) for preset in ("meanfield", ABM)}
    tables = {preset: table for preset, table in tables.items() if table}
    fig, axes = plt.subplots(1, len(tables), figsize=(6.5 * len(tables), 4), squeeze=False)
    for ax, (preset, table) in zip(axes[0], tables.items()):
        points = sorted({r for _, r in table})
        for i, policy in enumerate(POLICIES):
            if (policy, points[0]) not in table:
                continue
            y = [table[(policy, r)][0] for r in points]
            err = [table[(policy, r)][1] for r in points]
            ax.errorbar(points, y, yerr=err, fmt="o-", color=f"C{i}", capsize=3, label=policy)
        learned = _learned(out, preset)
        if learned is not None:  # the target's reference
            ax.plot(points, [_over_optimum(learned[(r, "adaptive")])[0] for r in points],
                    "k--", lw=1, label="adaptive (learned tables)")
        ax.axhline(0.9, color="grey", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("r_int (1/s)")
        ax.set_ylabel("steady productivity / mean-field optimum")
        ax.set_title(f"{preset}: rules that do not know r_int, more observations", fontsize=10)
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out / "observations.png")
    plt.close(fig)


def readme_section(out: Path) -> list[str]:
    """The more-observations part of results/README.md."""
    rows = read_csv(out / "observations.csv")
    table = pooled(rows)
    points = sorted({r for _, r in table})
    policies = [p for p in POLICIES if (p, points[0]) in table]
    runs = next(r["runs"] for r in rows if r["preset"] == "meanfield")
    lines = [
        "## More observations (`observations.csv`, `observations.png`)",
        "",
        "`meanfield` with `observe_corrective=True` (a DR's meetings with PLs alone) and "
        f"`tau_memory={FIELDS['tau_memory']:g}` (its rate of all meetings under a memory of "
        f"{FIELDS['tau_memory']:g} s), the dynamics unchanged; {runs} runs per policy and "
        f"training seed, seed {EVAL_SEED}, steady state, as fractions of the optimum "
        "(training seeds pooled). `regime` is `baselines.RegimeSwitching` (hedged individual "
        f"switching below an estimated r_int of {CROSSOVER:.3f}, the tables' feedback rules "
        "of r_int 1, 3 and 100 above it); `generalist` the committed generalist, which reads "
        "the paper's columns only; `generalist_obs` the generalist trained with both; "
        "`regime_gossip` the same rule where robots that meet also share those memories "
        "(`memory_gossip=True`), so that the swarm pools its estimates of r_int; "
        "`generalist_gossip` the generalist trained and evaluated with that sharing as well, "
        "its actor first fit to `regime` by behaviour cloning (`train.sweep`'s "
        "`GENERALIST_GOSSIP`).",
        "",
        "| policy | " + " | ".join(f"{r:g}" for r in points) + " | worst |",
        "|---|" + "---|" * (len(points) + 1),
    ]
    def line(name: str, ratios: list) -> str:
        return (f"| {name} | " + " | ".join(f"{m:.3f} ± {h:.3f}" for m, h in ratios)
                + f" | {min(m for m, _ in ratios):.3f} |")

    def held_up(preset: str, points: list) -> list[str]:
        held = pooled(rows, HELDUP_SEED, preset)
        if not all((GENERALIST_GOSSIP, r) in held for r in points):
            return []
        runs = next(r["runs"] for r in rows
                    if int(r["seed"]) == HELDUP_SEED and r["preset"] == preset)
        return [line(f"{GENERALIST_GOSSIP}, held up (seed {HELDUP_SEED}, {runs} runs a "
                     "training seed)", [held[(GENERALIST_GOSSIP, r)] for r in points])]

    lines += [line(p, [table[(p, r)] for r in points]) for p in policies]
    lines += held_up("meanfield", points)
    abm = pooled(rows, preset=ABM)
    if not abm:
        return lines
    points = sorted({r for _, r in abm})
    runs = next(r["runs"] for r in rows if r["preset"] == ABM)
    tau_p = {preset: make_config(preset).tau_p for preset in ("meanfield", ABM)}
    dt = make_config(ABM).dt
    grid = recipe_decision_steps(ABM, dt) * dt
    lines += [
        "",
        f"The same rules and policies at the `{ABM}` points (the options on top of it), "
        f"{runs} runs per policy and training seed, seed {EVAL_SEED}, as fractions of the "
        "mean-field optimum, beside the learned tables' simulated adaptive rule and best "
        f"simulated baseline (`learned_{ABM}.csv`, the same seed and runs). None of them was "
        f"made for `{ABM}`: their r_int, thresholds, rates and memory are `meanfield`'s, in "
        f"seconds, while `{ABM}`'s tau_p is {tau_p[ABM]:g} s against {tau_p['meanfield']:g} "
        "s, so its crossover between individual switching and a pool lies at a higher r_int. "
        f"The rules decide every step; the learned policies every {grid:g} s, the "
        "recipe's tau_p / 50 there (`train.policy.LearnedPolicy`).",
        "",
        "| policy | " + " | ".join(f"{r:g}" for r in points) + " | worst |",
        "|---|" + "---|" * (len(points) + 1),
    ]
    lines += [line(p, [abm[(p, r)] for r in points]) for p in POLICIES
              if all((p, r) in abm for r in points)]
    lines += held_up(ABM, points)
    learned = _learned(out, ABM)
    if learned is not None:
        from .learned import best_baseline

        lines += [line("adaptive (learned tables)",
                       [_over_optimum(learned[(r, "adaptive")]) for r in points]),
                  line("best simulated baseline (learned tables)",
                       [_over_optimum(best_baseline(learned, r)) for r in points])]
    return lines


def gossip_targets(out: Path) -> str:
    """The generalist's targets checked on ``generalist_gossip`` (the generalist on the
    config beyond the paper with ``memory_gossip``), on this step's runs and on its held-up
    runs: the two of ``meanfield``, and above the adaptive rule on ``paper_abm`` where that
    preset's rows and table are there; "" where ``meanfield``'s are missing. The adaptive
    rule's value at a point is the learned tables' (``learned_<preset>.csv``; the options
    change no dynamics, so its runs are those of the paper's config)."""
    path = out / "observations.csv"
    table = _learned(out, "meanfield")
    if not path.exists() or table is None:
        return ""
    rows = read_csv(path)

    def ratios(pool: dict) -> dict | None:
        points = sorted(r for p, r in pool if p == GENERALIST_GOSSIP)
        return {r: pool[(GENERALIST_GOSSIP, r)][0] for r in points} or None

    def adaptive(table: dict, points) -> dict:  # both ratios to one optimum
        return {r: _over_optimum(table[(r, "adaptive")])[0] for r in points}

    names = {EVAL_SEED: "this step's runs", HELDUP_SEED: "the held-up runs"}
    parts = []
    for seed, name in names.items():
        got = ratios(pooled(rows, seed))
        if got is None:
            return ""
        rule = adaptive(table, got)
        worst = min(got, key=got.get)
        parts.append(f"on {name}, at 0.90 of the optimum or more at "
                     f"{sum(v >= 0.90 for v in got.values())} of {len(got)} points "
                     f"(worst {got[worst]:.3f}, r_int {worst:g}) and above the simulated "
                     f"adaptive rule at {sum(got[r] > rule[r] for r in got)} of {len(got)}")
    text = (f"The generalist's targets for `{GENERALIST_GOSSIP}`, whose robots see more "
            "than the paper's and share their memories (so not the paper's generalist, "
            "whose targets the scorecard checks), on `meanfield`: " + "; ".join(parts))
    abm = {seed: ratios(pooled(rows, seed, ABM)) for seed in names}
    table = _learned(out, ABM)
    if None in abm.values() or table is None:
        return text + "."
    parts = []
    for seed, got in abm.items():
        rule = adaptive(table, got)
        worst = min(got, key=lambda r: got[r] / rule[r])
        parts.append(f"at {sum(got[r] > rule[r] for r in got)} of {len(got)} points on "
                     f"{names[seed]} (worst / adaptive {got[worst] / rule[worst]:.3f}, "
                     f"r_int {worst:g})")
    return (text + f". On `{ABM}`, where it was not trained, above the simulated adaptive "
            "rule " + " and ".join(parts) + ".")
