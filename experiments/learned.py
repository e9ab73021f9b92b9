"""The learned policies of ``results/policies/`` against the analytic optimum and the baselines.

For each preset and r_int of the training sweep (``train.sweep``): the analytic optimum
(and the family that attains it), eqs. 2, 6 and 7 for the optimal fixed configuration,
individual switching and the adaptive rule, the same baselines simulated (and individual
switching on the learned policies' decision grid, their reference where it is the
optimum; the one-rule feedback, searched for all of a preset's points at once), and every
trained MAPPO and IPPO policy simulated, each over ``EVAL_RUNS[preset]``
runs of the full-length episode (steady state: the last half). Learned policies act by sampling, as in training.
On ``meanfield`` the per-point MAPPO actors are simulated a second time deciding at their
robots' own events too (row ``mappo_events``, :data:`EVENTS`), beside their grid.
The runs of all training seeds of one (algorithm, r_int) are pooled for the mean and its
95% interval; the per-seed means are kept as well, so the spread between seeds shows.

Writes ``learned_<preset>.csv``, ``fig4b_learned.png`` and, from the training logs'
periodic evaluations, ``learning_curves.png``; part of ``sacrifice reproduce``.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np

from baselines.adaptive import PAPER_ALPHA
from sacrifice_env import analytic
from sacrifice_env.config import make_config
from sacrifice_env.evaluate import Summary, evaluate
from sacrifice_env.outputs import commit, csv_text, read_csv, save_figure, write_atomic

NOTES = {
    "meanfield": "Steady state (last half of T = 1000 s, {runs} runs per policy; {seeds}). "
    "The simulated adaptive rule uses each robot's own windowed "
    "rate, about 2 r_int / N, so at alpha = 0.01 it switches about 15 times faster than eq. 7's "
    "r_MS = alpha / r_int and sits near individual switching below the crossover; the "
    "\"adaptive eq. 7\" ratio compares with the paper's analytic scheme.",
    "paper_abm": "Steady state (last half of T = 200 s, {runs} runs per policy; {seeds}). "
    "The mean-field optimum assumes memoryless loss and basic collaboration; `paper_abm` has "
    "deterministic loss and smart collaboration, so simulated strategies can beat it (optimal "
    "fixed does at r_int >= 10): the best simulated baseline is the fairer reference here. "
    "Below the crossover (r_int = 1, 3) individual switching keeps the swarm in lockstep, "
    "and the 100 s window catches 7 of its productive phases where the long-run share is "
    "7.4, which puts it below rules that switch after a random delay: see the lockstep "
    "section.",
}
FEEDBACK_NOTE = (
    "\"feedback\" is this project's rule beyond the paper (`baselines/feedback.py`): a lost "
    "DR switches at a fixed rate only while its effective rate is below one threshold, a PL "
    "switches back only while its own is below another. Its three parameters were found per "
    "r_int by `baselines.feedback.search` (7 switching rates x 19 x 19 thresholds, {runs} runs "
    "each, the best {top} rerun on {confirm}; seeds 1000-1001, never the evaluation's); rates "
    "in 1/s, per r_int: {params}. \"best fixed (sim)\" is the N_PL whose fixed configuration simulates best "
    "(16 runs per N_PL, seed 1000), per r_int: {fixed}.")
# Runs per policy or training seed, per preset. One meanfield run's steady value scatters
# by about 0.02, a tenth of the optimum, so with 64 runs a table's 95% intervals were
# +-0.005 (2.5% of the optimum at r_int <= 0.7), as wide as the gaps they were meant to
# tell apart, and a pooled MAPPO value moved by 0.005 from one evaluation seed to another.
# With 512 the whole step took 827 s against 820 s with 64: paper_abm's points, run beside
# them, take the time. paper_abm's runs differ little (intervals of +-0.0002-0.002 with
# 64), and each is 10,000 steps against meanfield's 4,000.
EVAL_RUNS = {"meanfield": 512, "paper_abm": 64}
EVAL_SEED = 7
ALPHA = PAPER_ALPHA  # Fig. 4's alpha on meanfield; Fig. 5c's on paper_abm
PRESETS = ("meanfield", "paper_abm")
ALGOS = ("mappo", "ippo")
# the generalist: MAPPO trained on meanfield over the whole r_int range (train.sweep),
# evaluated at every point of both presets
GENERALIST = "generalist"
GENERALIST_GLOB = "mappo_meanfield_general_seed*.pt"
INDIVIDUAL_TAG = "_individual_seed"  # the sacrifice dilemma's runs (train.sweep.run_name)
LEARNED = (*ALGOS, GENERALIST)
# per-point MAPPO on meanfield deciding at its robots' own events too (train.policy's
# LearnedPolicy(events=True): also the step a robot is first seen lost and the step its
# PL_dagger ends, where on its grid it waits for the next decision of every 2 s): the same
# actors, trained on the grid alone, so a row of its own beside "mappo", not in LEARNED
EVENTS = "mappo_events"
EVENT_PRESETS = ("meanfield",)
# the simulated baselines of every table, in column order
BASELINE_ROWS = ("optimal_fixed", "best_fixed_sim", "individual", "adaptive", "feedback")
# individual switching deciding only when the learned policies do (every tau_p / 50): not
# one of BASELINE_ROWS, since it is individual switching with a handicap, but what the best
# rule below the crossover gives on the learned policies' grid
GRID_ROW = "individual_grid"
# the feedback rule with one parameter set for every r_int of a preset, found by
# baselines.feedback.search_all on the worst ratio to each point's reference (see reference):
# the hand-designed counterpart of the generalist (which, like it and the adaptive rule,
# does not know r_int); not one of BASELINE_ROWS, which are tuned per point
UNIVERSAL = "feedback_universal"
ALL_POINTS = "all"  # its r_int in the search cache


def runs_text(presets, runs: int | None = None) -> str:
    """A provenance's runs per policy: ``runs`` where a caller set it, else each of
    ``presets``' ``EVAL_RUNS`` ("512 on meanfield, 64 on paper_abm")."""
    if runs is not None:
        return str(runs)
    return ", ".join(f"{EVAL_RUNS[p]} on {p}" for p in dict.fromkeys(presets))


def recipe_decision_steps(preset: str, dt: float) -> int:
    """Core steps of ``dt`` between two decisions of the sweep's recipe on ``preset``."""
    from train.args import decision_steps
    from train.mappo import parse_args
    from train.sweep import settings

    return decision_steps(parse_args(["--preset", preset, *settings("mappo", preset)]), dt)


def _grid() -> dict[str, tuple[float, ...]]:
    from train.sweep import R_INT

    return R_INT


def _point(preset: str, r_int: float, policies: str, search_cache: str | None = None,
           universal: str | None = None) -> list[dict]:
    """Every strategy at one (preset, r_int), in a worker process; the one-rule feedback
    row too where ``universal`` gives its parameters (:func:`feedback_parameters`' text)."""
    import torch

    from baselines import AdaptiveSwitching, FixedModes, IndividualSwitching, OnGrid, OptimalFixed

    torch.set_num_threads(1)
    cfg = make_config(preset, r_int=r_int)
    opt = analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p)
    base = {"preset": preset, "r_int": r_int, "optimum": float(opt.productivity),
            "optimum_strategy": str(opt.strategy)}
    analytic_values = {
        "optimal_fixed": float(opt.by_strategy["fixed_integer"]),
        "individual": float(opt.by_strategy["individual"]),
        "adaptive": float(analytic.adaptive_productivity(cfg.N, cfg.r_L, r_int, cfg.tau_p,
                                                         ALPHA[preset])),
    }
    rows = []
    found = feedback_policy(cfg, search_cache)
    n_best = best_fixed_by_simulation(cfg)
    baselines = {"optimal_fixed": OptimalFixed(), "individual": IndividualSwitching(),
                 "adaptive": AdaptiveSwitching(alpha=ALPHA[preset], rate="all"),
                 "best_fixed_sim": FixedModes(n_best), "feedback": found.policy}
    parameters = {"best_fixed_sim": f"n_pl={n_best}",
                  "feedback": feedback_parameters(found.policy)}
    if universal is not None:
        baselines[UNIVERSAL] = feedback_from(universal)
        parameters[UNIVERSAL] = universal
    # individual switching on the learned policies' decision grid: a reference for them,
    # not a baseline of the tables' "best" (it is individual switching handicapped)
    steps = recipe_decision_steps(preset, cfg.dt)
    baselines[GRID_ROW] = OnGrid(IndividualSwitching(), steps, GRID_ROW)
    parameters[GRID_ROW] = f"decision_every={steps * cfg.dt:g}"
    analytic_values[GRID_ROW] = float(analytic.individual_switching_productivity(
        cfg.r_L, cfg.tau_p, decision_every=steps * cfg.dt))
    for name, policy in baselines.items():
        steady = evaluate(policy, cfg, EVAL_RUNS[preset], seed=EVAL_SEED).steady
        row = _row(base, name, analytic_values.get(name, float("nan")), [steady], [])
        rows.append({**row, "parameters": parameters.get(name, "")})
    groups = policy_groups(preset, r_int, policies) + event_groups(preset, r_int, policies)
    for name, files in groups:
        rows += _learned(name, files, cfg, base, GENERALIST_NOTE if name == GENERALIST else "")
    return rows


GENERALIST_NOTE = "MAPPO trained on meanfield, r_int log-uniform in [0.01, 100]"


def policy_groups(preset: str, r_int: float, policies) -> list[tuple[str, list[Path]]]:
    """The learned rows of one (preset, r_int) and their policy files, one per training
    seed: the per-point MAPPO and IPPO, then the generalist; a row without files is left out."""
    from train.sweep import run_name

    patterns = [(algo, run_name(algo, preset, r_int, 0).removesuffix("0") + "*.pt")  # ..._seed
                for algo in ALGOS] + [(GENERALIST, GENERALIST_GLOB)]
    groups = [(name, sorted(Path(policies).glob(pattern))) for name, pattern in patterns]
    return [(name, files) for name, files in groups if files]


def event_groups(preset: str, r_int: float, policies) -> list[tuple[str, list[Path]]]:
    """The row :data:`EVENTS` of one (preset, r_int) and its files, the per-point MAPPO's,
    on the presets of :data:`EVENT_PRESETS`; empty elsewhere or without them."""
    if preset not in EVENT_PRESETS:
        return []
    return [(EVENTS, files) for name, files in policy_groups(preset, r_int, policies)
            if name == "mappo"]


def learned_policy(name: str, path: Path):
    """The policy file ``path`` as row ``name`` of the tables acts: deciding at its robots'
    events too for :data:`EVENTS`, on its training's grid alone otherwise."""
    from train.policy import LearnedPolicy

    return LearnedPolicy(path, events=name == EVENTS)


def _learned(name: str, files: list[Path], cfg, base: dict, parameters: str) -> list[dict]:
    """One row pooling the policies ``files`` (one per training seed)."""
    runs = EVAL_RUNS[cfg.preset]
    per_seed = [evaluate(learned_policy(name, f), cfg, runs, seed=EVAL_SEED).steady
                for f in files]
    seeds = [f.stem.rsplit("_seed", 1)[1] for f in files]
    return [{**_row(base, name, float("nan"), per_seed, seeds), "parameters": parameters}]


# the feedback rule's search per preset (baselines.feedback.search's arguments): a paper_abm
# episode is 10,000 steps and its runs vary little, so it runs fewer; section 6 scores whole
# episodes from the all-DR start, so cylinder10's rule is searched on that measure. On
# meanfield the best 12 are confirmed on 256 runs: on 32 (a standard error of about 0.0035)
# the search at r_int = 0.3 kept a rule whose confirmation was a high draw (0.2026; 0.1944
# on the tables' 512 runs) over one that gives 0.1988; 256 keep the latter, for 178 s of
# search against 149 s.
FEEDBACK_SEARCH = {"meanfield": dict(runs=4, top=12, confirm_runs=256),
                   "paper_abm": dict(runs=2, top=12, confirm_runs=16),
                   "cylinder10": dict(runs=2, top=12, confirm_runs=16, metric="episode")}


def _search_key(cfg) -> tuple[str, str]:
    """A search's row in the cache: (preset, r_int), r_int empty where the robots meet by
    line of sight and r_int plays no part."""
    return cfg.preset, "" if cfg.interactions == "spatial" else f"{cfg.r_int:g}"


def feedback_policy(cfg, cache: str | None, **options):
    """The feedback rule of :func:`baselines.feedback.search` on ``cfg``, read from the
    ``cache`` CSV when it holds this (preset, r_int), else searched (seed ``SEARCH_SEED``,
    ``FEEDBACK_SEARCH``'s arguments updated with ``options``) and added to it. Deleting the
    file makes ``sacrifice reproduce`` search again."""
    from baselines.feedback import search

    key = _search_key(cfg)
    cached = _cached(cache, key)
    if cached is not None:
        return cached
    options = {**FEEDBACK_SEARCH.get(cfg.preset, FEEDBACK_SEARCH["meanfield"]), **options}
    found = search(cfg, seed=SEARCH_SEED, **options)
    if cache is not None:
        _add_to_cache(Path(cache), key, found)
    return found


def universal_policy(preset: str, cache: str | None, **options):
    """The one feedback rule for every r_int of ``preset``'s sweep
    (:func:`baselines.feedback.search_all`): each candidate is scored by its worst ratio to
    the points' references (:func:`reference`) over the sweep, with
    ``FEEDBACK_SEARCH[preset]``'s arguments (updated with ``options``) at every point. Read
    from and added to ``cache`` as :func:`feedback_policy` does, under r_int ``ALL_POINTS``."""
    from baselines.feedback import search_all

    key = (preset, ALL_POINTS)
    cached = _cached(cache, key)
    if cached is not None:
        return cached
    cfgs = [make_config(preset, r_int=r) for r in _grid()[preset]]
    found = search_all(cfgs, [reference(c) for c in cfgs], seed=SEARCH_SEED,
                       **{**FEEDBACK_SEARCH[preset], **options})
    if cache is not None:
        _add_to_cache(Path(cache), key, found)
    return found


def reference(cfg) -> float:
    """What the one-rule search scores a point against: the larger of the analytic optimum
    and the best fixed configuration simulated (:func:`fixed_by_simulation`, search seed).
    On ``paper_abm`` simulated pools beat the mean-field optimum by up to 30% at r_int 10
    and 30, so the optimum alone would leave those points out of a worst ratio; on
    ``meanfield`` the simulated pool is at most 2.4% above the optimum (r_int = 1, its 16
    runs per N_PL)."""
    optimum = analytic.analytic_optimum(cfg.N, cfg.r_L, cfg.r_int, cfg.tau_p).productivity
    return max(float(optimum), float(fixed_by_simulation(cfg).max()))


def _universal(preset: str, cache: str | None) -> str:
    """:func:`universal_policy`'s parameters, in a worker process of one thread."""
    import torch

    torch.set_num_threads(1)
    return feedback_parameters(universal_policy(preset, cache).policy)


def _cached(cache: str | None, key: tuple[str, str]):
    """The search result cached under ``key`` (preset, r_int text), or None."""
    if cache is not None and Path(cache).exists():
        for row in read_csv(cache):
            if (row["preset"], row["r_int"]) == key:
                return search_result(feedback_from(row))
    return None


def feedback_parameters(policy) -> str:
    """A feedback rule's three parameters as the tables print them."""
    return (f"switch_rate={policy.switch_rate:g} dr_below={policy.dr_below:.6g} "
            f"pl_below={policy.pl_below:.6g}")


def feedback_from(values) -> FeedbackSwitching:
    """The feedback rule of a mapping with its three parameters: a row of the search cache,
    or the text of :func:`feedback_parameters` (``"switch_rate=4 dr_below=..."``)."""
    from baselines.feedback import FeedbackSwitching

    if isinstance(values, str):
        values = dict(item.split("=") for item in values.split())
    return FeedbackSwitching(float(values["switch_rate"]), float(values["dr_below"]),
                             float(values["pl_below"]))


def search_result(policy):
    from baselines.feedback import SearchResult

    return SearchResult(policy, float("nan"), 0)


def _add_to_cache(path: Path, key, found) -> None:
    import fcntl

    # the points of one reproduce run in parallel processes: one writer at a time
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        rows = [r for r in (read_csv(path) if path.exists() else [])
                if (r["preset"], r["r_int"]) != key]
        for r in rows:  # rows written before the search had a choice of metric
            r.setdefault("search_score", r.pop("search_steady", ""))
            r.setdefault("metric", "steady")
        p = found.policy
        rows.append({"preset": key[0], "r_int": key[1], "switch_rate": repr(p.switch_rate),
                     "dr_below": repr(p.dr_below), "pl_below": repr(p.pl_below),
                     "search_score": f"{found.score:.5f}", "candidates": found.candidates,
                     "metric": found.metric})
        rows.sort(key=lambda r: (r["preset"], _r_order(r["r_int"])))
        prov = (f"baselines.feedback.search per (preset, r_int), seed {SEARCH_SEED} "
                f"(its arguments per preset: {FEEDBACK_SEARCH}); r_int {ALL_POINTS}: one rule "
                "for the preset's whole sweep (baselines.feedback.search_all, scored by its "
                "worst ratio to experiments.learned.reference); read back by sacrifice "
                f"reproduce, delete to search again; commit {commit()}")
        write_atomic(path, csv_text(rows, prov))
    path.with_suffix(".lock").unlink(missing_ok=True)


def _r_order(text: str) -> float:
    """A cache row's place among its preset's: no r_int first, the one-rule row last."""
    return 0.0 if text == "" else math.inf if text == ALL_POINTS else float(text)


SEARCH_RUNS = 16  # runs per N_PL in the search for the best fixed configuration
SEARCH_SEED = 1000  # the searches' own seed, never the evaluation's


def fixed_by_simulation(cfg, metric: str = "steady", runs: int = SEARCH_RUNS) -> np.ndarray:
    """The simulated ``metric`` (``"steady"`` or ``"episode"``) of the fixed configuration
    with N_PL = 0..N PLs, the mean of ``runs`` runs each on the search seed: eq. 2's curve
    as the simulation gives it, which need not follow eq. 2 (``paper_abm`` has
    deterministic loss and smart collaboration)."""
    import torch

    from baselines import FixedModes

    counts = torch.arange(cfg.N + 1).repeat_interleave(runs)
    initial = torch.arange(cfg.N).view(1, -1) < counts.view(-1, 1)
    res = evaluate(FixedModes(0), cfg, len(counts), seed=SEARCH_SEED, initial_pl=initial)
    return np.asarray(getattr(res, metric), dtype=float).reshape(cfg.N + 1, runs).mean(axis=1)


def best_fixed_by_simulation(cfg, metric: str = "steady", runs: int = SEARCH_RUNS) -> int:
    """The N_PL (0..N) whose fixed configuration has the highest simulated ``metric``
    (:func:`fixed_by_simulation`): the best fixed mode of the simulation, which need not be
    eq. 3's."""
    return int(fixed_by_simulation(cfg, metric, runs).argmax())


def _row(base: dict, strategy: str, analytic_value: float, per_seed: list, seeds: list) -> dict:
    pooled = Summary.of(np.concatenate(per_seed))
    means = [float(np.mean(s)) for s in per_seed]
    return {**base, "strategy": strategy, "analytic": analytic_value,
            "sim_steady_mean": pooled.mean, "sim_steady_ci95": pooled.ci95,
            "runs": sum(len(s) for s in per_seed), "training_seeds": " ".join(seeds),
            "seed_means": " ".join(f"{m:.4f}" for m in means),
            "sim_to_optimum": pooled.mean / base["optimum"]}


def learned(out: Path, policies: Path | None = None, ray: str | None = None,
            workers: int | None = None) -> dict[str, list[dict]]:
    """Evaluate every preset's grid; write the CSVs and the figure. Returns rows by preset.
    The points run in local processes, one per core (or ``workers``), or with ``ray`` (an address, see
    :func:`sacrifice_env.points.run`) as Ray tasks: the same rows either way. On a Ray
    cluster, ``out`` must be on a file system that every node sees (the policies are read
    from it and the feedback search's cache is written to it)."""
    from sacrifice_env.points import run_all

    policies = Path(policies) if policies is not None else out / "policies"
    grid = _grid()
    cache = str((out / "feedback_search.csv").resolve())
    start = time.perf_counter()
    # the one-rule searches first (read from the cache where it holds them), a preset a process
    universal = dict(zip(PRESETS, run_all(
        _universal, [(p, cache) for p in PRESETS], what="one-rule search",
        job="one-rule feedback search", ray=ray, workers=workers or os.cpu_count() or 1,
        desc="one-rule feedback searches")))
    points = [(p, r, str(policies.resolve()), cache, universal[p])
              for p in PRESETS for r in grid[p]]
    results = run_all(_point, points, what="evaluation point", job="learned-policy evaluation",
                      ray=ray, workers=workers or os.cpu_count() or 1,
                      desc="learned-policy points")
    by_preset: dict[str, list[dict]] = {p: [] for p in PRESETS}
    for (p, *_), rows in zip(points, results):
        by_preset[p] += rows
    for p, rows in by_preset.items():
        cfg = make_config(p)
        prov = (f"sacrifice reproduce (learned policies): preset {p} (N={cfg.N}, T={cfg.T:g}, "
                f"dt={cfg.dt:g}), r_int in {list(grid[p])}, {EVAL_RUNS[p]} runs per policy, "
                f"seed {EVAL_SEED}, steady state = last half; adaptive alpha={ALPHA[p]:g} "
                f"(rate=all); policies from {policies}; commit {commit()}")
        write_atomic(out / f"learned_{p}.csv", csv_text(rows, prov))
    plot(out)
    plot_curves(out)
    print(f"learned policies: {len(points)} points in {time.perf_counter() - start:.1f} s")
    return by_preset


def read(out: Path, preset: str) -> dict[tuple[float, str], dict]:
    """``{(r_int, strategy): row}`` of ``learned_<preset>.csv``."""
    return {(float(r["r_int"]), r["strategy"]): r for r in read_csv(out / f"learned_{preset}.csv")}


def best_baseline(table: dict[tuple[float, str], dict], r_int: float) -> dict:
    """The row of the best of ``BASELINE_ROWS`` at ``r_int`` by its simulated mean: the
    tables' "best sim baseline"."""
    return max((table[(r_int, b)] for b in BASELINE_ROWS if (r_int, b) in table),
               key=lambda row: float(row["sim_steady_mean"]))


def plot(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    curve = np.geomspace(1e-2, 1e2, 200)
    styles = {"adaptive": ("tab:green", "s"), "mappo": ("tab:red", "o"), "ippo": ("tab:purple", "^"),
              GENERALIST: ("tab:brown", "*"),
              UNIVERSAL: ("tab:olive", "X"),
              "optimal_fixed": ("tab:blue", "D"), "individual": ("tab:orange", "v")}
    for ax, preset in zip(axes, PRESETS):
        if not (out / f"learned_{preset}.csv").exists():
            ax.set_visible(False)
            continue
        table = read(out, preset)
        cfg = make_config(preset)
        opt = analytic.analytic_optimum(cfg.N, cfg.r_L, curve, cfg.tau_p)
        ax.plot(curve, opt.productivity, "k-", lw=2, label="analytic optimum")
        ax.plot(curve, opt.by_strategy["fixed"], "--", color="tab:blue", lw=1, label="optimal fixed (eq. 2-3)")
        ax.plot(curve, opt.by_strategy["individual"], "--", color="tab:orange", lw=1,
                label="individual (eq. 6)")
        ax.plot(curve, analytic.adaptive_productivity(cfg.N, cfg.r_L, curve, cfg.tau_p, ALPHA[preset]),
                "--", color="tab:green", lw=1, label=f"adaptive, eq. 7 (alpha={ALPHA[preset]:g})")
        for strategy, (color, marker) in styles.items():
            pts = sorted((r, row) for (r, s), row in table.items() if s == strategy)
            if not pts:
                continue
            x = [r for r, _ in pts]
            y = [float(row["sim_steady_mean"]) for _, row in pts]
            e = [float(row["sim_steady_ci95"]) for _, row in pts]
            label = {"mappo": "MAPPO (sim)", "ippo": "IPPO (sim)",
                     GENERALIST: "MAPPO generalist (sim)",
                     UNIVERSAL: "feedback, one rule (sim)"}.get(strategy, f"{strategy} (sim)")
            ax.errorbar(x, y, yerr=e, fmt=marker, color=color, ms=6 if strategy in LEARNED else 4,
                        mfc="none" if strategy not in LEARNED else color, capsize=2, label=label)
        ax.set_xscale("log")
        ax.set_xlabel("interaction rate r_int (1/s)")
        ax.set_ylabel("steady-state productivity <Pi>/N")
        ax.set_title(f"{preset}: N={cfg.N}, tau_p={cfg.tau_p:g} s, {cfg.loss} loss\n"
                     "(lines: mean-field model at its rates; points: simulated)", fontsize=10)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    save_figure(fig, out / "fig4b_learned.png")
    plt.close(fig)


def curves(policies: Path, preset: str) -> dict[tuple[str, float], list[dict]]:
    """The periodic evaluations of every training log of ``preset`` that has them, by
    (algorithm, r_int): one list of rows (iteration, frames, seconds so far, evaluated
    steady state / optimum) per training seed. The generalist's (``GENERALIST``, only on
    meanfield) are at r_int = 1, its training's evaluation point."""
    out: dict[tuple[str, float], list[list[dict]]] = {}
    logs = [(log.name.split("_", 1)[0], float(log.name.split("_rint", 1)[1].split("_seed", 1)[0]), log)
            for log in sorted(Path(policies).glob(f"*_{preset}_rint*_seed*.log.csv"))
            if INDIVIDUAL_TAG not in log.name]  # the dilemma's runs are experiments.dilemma's
    logs += [(GENERALIST, 1.0, log) for log in
             sorted(Path(policies).glob(f"mappo_{preset}_general_seed*.log.csv"))]
    for algo, r_int, log in logs:
        rows, seconds, points = read_csv(log), 0.0, []
        for row in rows:
            seconds += float(row["seconds"])
            if row.get("eval_steady") and row.get("optimum") not in (None, "", "nan"):
                points.append({"iteration": int(row["iteration"]), "frames": int(row["frames"]),
                               "seconds": seconds,
                               "ratio": float(row["eval_steady"]) / float(row["optimum"])})
        if points:
            out.setdefault((algo, r_int), []).append(points)
    return out


def first_at(points: list[dict], level: float) -> dict | None:
    """The first periodic evaluation at or above ``level`` of the optimum, or None."""
    return next((p for p in points if p["ratio"] >= level), None)


def plot_curves(out: Path) -> None:
    """learning_curves.png: evaluated steady state / optimum against frames, one panel per
    (preset, algorithm), one line per r_int and training seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(p, a) for p in PRESETS for a in LEARNED
              if any(k[0] == a for k in curves(out / "policies", p))]
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    cmap = plt.get_cmap("viridis")
    for ax, (preset, algo) in zip(axes[0], panels):
        data = {r: seeds for (a, r), seeds in curves(out / "policies", preset).items() if a == algo}
        for i, (r, seeds) in enumerate(sorted(data.items())):
            color = cmap(i / max(1, len(data) - 1))
            for k, points in enumerate(seeds):
                ax.plot([p["frames"] for p in points], [p["ratio"] for p in points], "-o",
                        ms=3, color=color, alpha=0.8, label=f"r_int={r:g}" if k == 0 else None)
        ax.axhline(0.95, color="k", ls=":", lw=1, label="0.95 of the optimum")
        ax.set_xlabel("training frames (decisions of one swarm)")
        ax.set_ylabel("evaluated steady state / analytic optimum")
        title = "MAPPO generalist (evaluated at r_int = 1)" if algo == GENERALIST else algo.upper()
        ax.set_title(f"{title} on {preset}", fontsize=10)
        ax.set_ylim(0, 1.3)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, out / "learning_curves.png")
    plt.close(fig)


def training_costs(policies: Path) -> dict[str, dict]:
    """Per algorithm and preset, from the committed training logs: runs, iterations, frames,
    wall seconds per run (collection + update, evaluation excluded) and median frames/s."""
    costs: dict[str, dict] = {}
    for log in sorted(Path(policies).glob("*.log.csv")):
        algo, preset = log.name.split("_rint")[0].split("_seed")[0].split("_", 1)
        rows = read_csv(log)
        name = f"{algo} {preset.replace('_general_gossip', ' generalist, gossip')}"
        name = name.replace('_general_obs', ' generalist, more observations')
        name = name.replace("_general", " generalist")
        if INDIVIDUAL_TAG in log.name:
            name += " individual reward"
        entry = costs.setdefault(name, {"runs": 0, "seconds": [], "collect": [],
                                                      "train": [], "iters": set(),
                                                      "per_iter": 0})
        entry["runs"] += 1
        entry["iters"].add(len(rows))
        entry["per_iter"] = int(rows[-1]["frames"]) // len(rows)
        entry["seconds"].append(sum(float(r["seconds"]) for r in rows))
        entry["collect"] += [float(r["collect_fps"]) for r in rows]
        entry["train"] += [float(r["train_fps"]) for r in rows]
    return costs


def _seed_text(policies: Path, preset: str, runs: int) -> str:
    """How many training seeds each algorithm pools, from the policy files' names, with
    ``runs`` per seed."""
    parts = []
    for algo in ALGOS:
        seeds = {f.name.rsplit("_seed", 1)[1] for f in Path(policies).glob(f"{algo}_{preset}_rint*_seed*.pt")
                 if INDIVIDUAL_TAG not in f.name}
        if seeds:
            many = "s" if len(seeds) > 1 else ""
            parts.append(f"{algo.upper()} pools {len(seeds)} training seed{many}, "
                         f"{len(seeds) * runs} runs")
    seeds = list(Path(policies).glob(GENERALIST_GLOB))
    if seeds:
        parts.append(f"the generalist pools {len(seeds)}, {len(seeds) * runs} runs")
    return "; ".join(parts) if parts else "no trained policies"


def _grid_section(table: dict) -> list[str]:
    """Markdown, at the points whose optimum is individual switching: it every step and on
    the learned policies' decision grid, and the learned policies against the latter."""
    points = sorted(r for (r, s), row in table.items()
                    if s == GRID_ROW and row["optimum_strategy"] == "individual")
    if not points:
        return []
    every = table[(points[0], GRID_ROW)]["parameters"].split("=")[1]
    lines = [f"The learned policies decide every {every} s (tau_p / 50) and keep their mode in "
             "between, so a lost robot waits for the next decision, and so does a PL whose "
             "PL_dagger has ended. \"individual, on the grid\" is individual switching under the "
             "same handicap (`baselines.OnGrid`), eq. 6 with that wait \"eq. 6 + wait\" "
             "(`analytic.individual_switching_productivity(..., decision_every)`: a cycle "
             f"1/r_L + tau_p + {every} s, memoryless loss as in eq. 6). At the points whose "
             "optimum is individual switching it is the reference for a policy on that grid:", "",
             "| r_int | individual, every step | individual, on the grid | eq. 6 + wait "
             "| MAPPO | IPPO | MAPPO / on the grid | IPPO / on the grid |", "|" + "---|" * 8]
    for r in points:
        grid = table[(r, GRID_ROW)]
        g = float(grid["sim_steady_mean"])
        cells = [f"{r:g}"]
        for name in ("individual", GRID_ROW):
            row = table[(r, name)]
            cells.append(f"{float(row['sim_steady_mean']):.4f} ± {float(row['sim_steady_ci95']):.4f}")
        cells.append(f"{float(grid['analytic']):.4f}")
        ratios = []
        for algo in ALGOS:
            row = table.get((r, algo))
            cells.append("not trained" if row is None else
                         f"{float(row['sim_steady_mean']):.4f} ± {float(row['sim_steady_ci95']):.4f}")
            ratios.append("" if row is None else f"{float(row['sim_steady_mean']) / g:.3f}")
        lines.append("| " + " | ".join(cells + ratios) + " |")
    return lines + [""]


def _events_section(table: dict) -> list[str]:
    """Markdown: the per-point MAPPO on its grid and deciding at its robots' events too
    (:data:`EVENTS`), as fractions of the optimum and of the best simulated baseline."""
    points = sorted(r for r, s in table if s == EVENTS)
    if not points:
        return []
    lines = ["The same per-point MAPPO actors deciding at their robots' own events too "
             "(\"MAPPO, at events too\", row `mappo_events`; `LearnedPolicy(path, events=True)`): "
             "on the grid and also at the step a robot is first seen lost and the step its "
             "PL_dagger ends, with the probability of a grid decision, so that neither waits "
             "for the next decision. The actors were trained and chosen on the grid alone:", "",
             "| r_int | MAPPO / optimum | MAPPO, at events too / optimum "
             "| MAPPO, at events too / best sim baseline | best sim baseline |",
             "|---|---|---|---|---|"]
    for r in points:
        opt = float(table[(r, EVENTS)]["optimum"])
        events = float(table[(r, EVENTS)]["sim_steady_mean"])
        grid = table.get((r, "mappo"))
        on_grid = "" if grid is None else f"{float(grid['sim_steady_mean']) / opt:.3f}"
        best = best_baseline(table, r)
        lines.append(f"| {r:g} | {on_grid} | {events / opt:.3f} "
                     f"| {events / float(best['sim_steady_mean']):.3f} | {best['strategy']} |")
    return lines + [""]


UNIVERSAL_NOTE = (
    "One rule for every r_int: \"feedback, one rule\" is the feedback rule with a single "
    "parameter set for all of the preset's points ({params}), found by "
    "`baselines.feedback.search_all` on the same grid, runs and seeds as the per-point "
    "search, each candidate scored by its worst ratio over the points to the larger of the "
    "optimum and the best fixed configuration simulated. "
    "Like the generalist and the adaptive rule it does not know r_int, so it is the "
    "generalist's hand-designed reference; it is not one of the per-point baselines above.")


BEST = "best"  # the best of BASELINE_ROWS at a point


def _universal_section(table: dict) -> list[str]:
    """Markdown: the rules that do not know r_int (adaptive, the one-rule feedback, the
    generalist) as fractions of the optimum, beside the best per-point baseline."""
    points = sorted(r for r, s in table if s == UNIVERSAL)
    if not points:
        return []
    names = [("adaptive", "adaptive"), (UNIVERSAL, "feedback, one rule"),
             (GENERALIST, "generalist"), (BEST, "best per-point baseline")]
    lines = [UNIVERSAL_NOTE.format(params=table[(points[0], UNIVERSAL)]["parameters"]), "",
             "| r_int | " + " | ".join(f"{label} / optimum" for _, label in names)
             + " | generalist / one rule |", "|" + "---|" * (len(names) + 2)]
    worst = {name: math.inf for name, _ in names}
    for r in points:
        opt = float(table[(r, UNIVERSAL)]["optimum"])
        cells = [f"{r:g}"]
        best = best_baseline(table, r)
        for name, _ in names:
            row = best if name == BEST else table.get((r, name))
            if row is None:
                cells.append("")
                continue
            value = float(row["sim_steady_mean"]) / opt
            worst[name] = min(worst[name], value)
            cells.append(f"{value:.3f}")
        gen, one = table.get((r, GENERALIST)), table[(r, UNIVERSAL)]
        cells.append("" if gen is None else
                     f"{float(gen['sim_steady_mean']) / float(one['sim_steady_mean']):.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("| worst | " + " | ".join("" if math.isinf(worst[n]) else f"{worst[n]:.3f}"
                                          for n, _ in names) + " | |")
    return lines + [""]


def readme_section(out: Path) -> list[str]:
    """Markdown: every strategy's steady state and the ratios learned / optimum and
    learned / adaptive (simulated) at every point."""
    lines = ["## Learned policies (MAPPO, IPPO) against the optimum and the adaptive rule", ""]
    if (out / "certified_optimum.csv").exists():
        cert = read_csv(out / "certified_optimum.csv")
        gap = max(float(r["family_optimum"]) - float(r["certified_upper"]) for r in cert)
        lines += ["The reference \"optimum\" is the family optimum of eqs. 2-8. On `meanfield` "
                  "the certified optimum over all policies (above) is never above it, and "
                  f"below it by at most {gap:.1e}, so every ratio to it is a ratio to the best "
                  "any policy can do, or conservative by that much.", ""]
    for preset in PRESETS:
        if not (out / f"learned_{preset}.csv").exists():
            continue
        table = read(out, preset)

        def cell(r, strategy):
            row = table.get((r, strategy))
            if row is None:
                return "not trained" if strategy in LEARNED else ""
            return f"{float(row['sim_steady_mean']):.3f} ± {float(row['sim_steady_ci95']):.3f}"

        def ratio(r, a, b):
            ra, rb = table.get((r, a)), table.get((r, b))
            if ra is None or rb is None:
                return ""
            return f"{float(ra['sim_steady_mean']) / float(rb['sim_steady_mean']):.3f}"

        lines += [f"### `{preset}` (`learned_{preset}.csv`)", "",
                  f"| r_int | optimum (family) | optimal fixed | best fixed (sim) | individual "
                  f"| adaptive (alpha={ALPHA[preset]:g}) | feedback | MAPPO | IPPO | generalist "
                  f"| MAPPO / optimum | MAPPO / adaptive sim | MAPPO / adaptive eq. 7 "
                  f"| MAPPO / best sim baseline | IPPO / optimum | IPPO / adaptive sim "
                  f"| generalist / optimum | generalist / adaptive sim | feedback / optimum |",
                  "|" + "---|" * 19]
        for r in sorted({r for r, _ in table}):
            top = table[(r, "adaptive")]
            opt = float(top["optimum"])
            best = float(best_baseline(table, r)["sim_steady_mean"])
            ratios = []
            for algo in LEARNED:
                row = table.get((r, algo))
                mean = math.nan if row is None else float(row["sim_steady_mean"])
                ratios += [f"{mean / opt:.3f}", ratio(r, algo, "adaptive")]
                if algo == "mappo":
                    ratios += [f"{mean / float(top['analytic']):.3f}", f"{mean / best:.3f}"]
            fb = table.get((r, "feedback"))
            ratios.append("" if fb is None else f"{float(fb['sim_steady_mean']) / opt:.3f}")
            cells = [f"{r:g}", f"{opt:.3f} ({top['optimum_strategy']})"]
            cells += [cell(r, s) for s in BASELINE_ROWS + LEARNED]
            lines.append("| " + " | ".join(cells + ratios).replace("nan", "") + " |")
        lines.append("")
        runs = int(next(row["runs"] for (_, s), row in table.items() if s == "adaptive"))
        lines.append(NOTES[preset].format(runs=runs,
                                          seeds=_seed_text(out / "policies", preset, runs)))
        lines.append("")
        search = FEEDBACK_SEARCH[preset]
        lines.append(FEEDBACK_NOTE.format(
            runs=search["runs"], top=search["top"], confirm=search["confirm_runs"], params="; ".join(f"{r:g}: {table[(r, 'feedback')]['parameters']}"
                             for r in sorted({r for r, _ in table}) if (r, "feedback") in table),
            fixed=", ".join(f"{r:g}: {table[(r, 'best_fixed_sim')]['parameters'].split('=')[1]}"
                            for r in sorted({r for r, _ in table})
                            if (r, "best_fixed_sim") in table)))
        lines.append("")
        lines += _grid_section(table)
        lines += _events_section(table)
        lines += _universal_section(table)
    for preset in PRESETS:
        data = curves(out / "policies", preset)
        if not data:
            continue
        lines += [f"Time to 95% of the optimum on `{preset}` (`learning_curves.png`), from the "
                  "periodic evaluations of the training logs: the first evaluation at or above "
                  "0.95, frames and training seconds so far (collection + update), per seed. "
                  "A periodic evaluation has the run's own few runs (16 in the recipe, on its "
                  "own seeds), whose 95% interval is 3-8% of the optimum on `meanfield` "
                  "below the crossover, so a first crossing there can be a high draw:", "",
                  "| algorithm | r_int | seeds at 0.95 | frames | seconds | last evaluation / optimum |",
                  "|---|---|---|---|---|---|"]
        for (algo, r), seeds in sorted(data.items()):
            hits = [first_at(points, 0.95) for points in seeds]
            frames = " ".join("-" if h is None else f"{h['frames']:,}" for h in hits)
            secs = " ".join("-" if h is None else f"{h['seconds']:.0f}" for h in hits)
            last = " ".join(f"{points[-1]['ratio']:.3f}" for points in seeds)
            reached = sum(h is not None for h in hits)
            lines.append(f"| {algo} | {r:g} | {reached} of {len(seeds)} | {frames} | {secs} | {last} |")
        lines.append("")
    costs = training_costs(out / "policies")
    if costs:
        lines += ["Training cost, from the logs in `policies/` (collection + update; the periodic "
                  "evaluations excluded), each run on one thread, two or three processes (runs "
                  "or the feedback search) at a time on the 2-core machine. Frames are the "
                  "swarm's decisions, one every tau_p / 50 (2 s on meanfield, 0.2 s on paper_abm):", "",
                  "| runs | iterations x frames | wall time per run, median (min-max) | "
                  "collection frames/s | update frames/s (x 4 epochs) |", "|---|---|---|---|---|"]
        for name, c in costs.items():
            sec = np.array(c["seconds"])
            iters = "-".join(str(i) for i in sorted({min(c["iters"]), max(c["iters"])}))
            lines.append(f"| {c['runs']} {name} | {iters} x {c['per_iter']:,} | "
                         f"{np.median(sec):.0f} s ({sec.min():.0f}-{sec.max():.0f}) | "
                         f"{np.median(c['collect']):,.0f} | {np.median(c['train']):,.0f} |")
        lines.append("")
    return lines
