"""``sacrifice benchmark``: score a policy on every task of the suite (issue #14).

    sacrifice benchmark --policy adaptive
    sacrifice benchmark --policy results/policies/mappo_meanfield_general_seed*.pt --out b.csv

Each task of :data:`sacrifice_env.tasks.TASKS` fixes a config and a protocol (runs, seed,
measure). A policy's raw score is its mean productivity on that measure; its normalised
score is 0 at the paper's adaptive rule and 1 at the task's best reference: the best of
the simulated baselines and, where the mean-field closed forms hold exactly, the analytic
optimum. A bound that no strategy reaches (changing regimes) is reported beside it, never
used to normalise.

The references (every baseline on every task, the feedback rule searched per task on its
own seeds) are computed once and kept in ``results/benchmark_references.csv``; a task whose
protocol changed is computed again. Trained policy files (several: the training seeds of
one policy, pooled) are scored on the tasks with their robot count; the others are
reported as not applicable.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sacrifice_env.evaluate import Summary, evaluate
from sacrifice_env.outputs import commit, csv_text, read_csv, save_figure, write_atomic
from sacrifice_env.tasks import TASKS, Task

from .learned import SEARCH_SEED  # the references' searches: never the tasks' seed
from .learned import feedback_from

# the simulated baselines of every task, in table order; "adaptive" is the 0 of the scale
REFERENCE_POLICIES = ("optimal_fixed", "best_fixed_sim", "individual", "adaptive", "feedback")
REFERENCES = "results/benchmark_references.csv"
FIXED_SEARCH_RUNS = 16
SCENARIO_SEARCH_RUNS = 2
# the scenarios' searches confirm on 32 runs, as every search did when their references in
# benchmark_references.csv were computed; the learned tables' meanfield points now use 256
SCENARIO_CONFIRM_RUNS = 32
# a tiny grid for --quick: two switching rates, three thresholds
QUICK_SEARCH = dict(switch_rates=(1.0, 4.0), counts=(0.5, 2.0, 8.0), runs=1, top=2,
                    confirm_runs=2)


# config fields added after the suite's first references: left out of the fingerprint
# while they hold their defaults, so that a new field leaves the references of the tasks
# that do not use it valid (their configs behave as before it existed)
LATER_FIELDS = ("r_L_factor", "tau_p_factor", "observe_corrective", "tau_memory",
                "memory_gossip")


def config_text(cfg) -> str:
    """The config's repr, without the :data:`LATER_FIELDS` at their defaults."""
    parts = [f"{f.name}={getattr(cfg, f.name)!r}" for f in dataclasses.fields(cfg)
             if f.repr and not (f.name in LATER_FIELDS and getattr(cfg, f.name) == f.default)]
    return f"{type(cfg).__qualname__}({', '.join(parts)})"


def fingerprint(task: Task) -> str:
    """A short hash of everything that decides a task's scores (its config and protocol):
    references made for another protocol are not reused."""
    text = json.dumps([config_text(task.config), task.metric, task.runs, task.seed])
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def measure(policy, task: Task, runs: int | None = None) -> np.ndarray:
    """Per-run values of the task's measure under ``policy``."""
    res = evaluate(policy, task.config, runs or task.runs, seed=task.seed)
    return res.steady if task.metric == "steady" else res.episode


def feedback_rule(task: Task, quick: bool = False, search_cache: str | None = None):
    """The feedback rule searched on the task (seed ``SEARCH_SEED``, the task's measure).
    The paper's tasks reuse the learned tables' searches (``search_cache``) when they hold
    their config."""
    from baselines.feedback import search

    from .learned import FEEDBACK_SEARCH, feedback_policy

    cfg = task.config
    if quick:
        return search(cfg, seed=SEARCH_SEED, metric=task.metric, **QUICK_SEARCH).policy
    options = {k: v for k, v in FEEDBACK_SEARCH.get(cfg.preset, FEEDBACK_SEARCH["meanfield"]).items()
               if k != "metric"}
    if task.scenario == "paper" and search_cache is not None:
        return feedback_policy(cfg, search_cache, metric=task.metric).policy
    # the scenarios screen the grid on 2 runs a set (the learned tables' meanfield points on
    # 4), then confirm the best 12: half the cost, the same final comparison
    options["runs"] = min(options["runs"], SCENARIO_SEARCH_RUNS)
    options["confirm_runs"] = min(options["confirm_runs"], SCENARIO_CONFIRM_RUNS)
    return search(cfg, seed=SEARCH_SEED, metric=task.metric, **options).policy


def baseline_policies(task: Task, quick: bool = False, search_cache: str | None = None) -> dict:
    """Every reference policy of a task, with its parameters as text."""
    from baselines import AdaptiveSwitching, FixedModes, IndividualSwitching, OptimalFixed
    from baselines.adaptive import PAPER_ALPHA

    from .learned import best_fixed_by_simulation, feedback_parameters

    alpha = PAPER_ALPHA[task.preset]
    n_best = best_fixed_by_simulation(task.config, task.metric,
                                      runs=2 if quick else FIXED_SEARCH_RUNS)
    feedback = feedback_rule(task, quick, search_cache)
    if task.config.spatial:  # section 6's rule: the effective rate (experiments.hardware)
        adaptive = AdaptiveSwitching(alpha=alpha, rate="effective", warmup="pl")
        described = f"alpha={alpha:g} rate=effective warmup=pl"
    else:
        adaptive = AdaptiveSwitching(alpha=alpha, rate="all")
        described = f"alpha={alpha:g}"
    return {
        "optimal_fixed": (OptimalFixed(), f"n_pl={OptimalFixed().initial_pl(task.config)}"),
        "best_fixed_sim": (FixedModes(n_best), f"n_pl={n_best}"),
        "individual": (IndividualSwitching(), ""),
        "adaptive": (adaptive, described),
        "feedback": (feedback, feedback_parameters(feedback)),
    }


def task_references(name: str, path: str, quick: bool, search_cache: str | None,
                    tasks: dict | None = None) -> list[dict]:
    """Every reference policy on one task, written into the references CSV at ``path`` as
    soon as it is done (one writer at a time): a worker's whole job."""
    import torch

    torch.set_num_threads(1)
    task = (tasks or TASKS)[name]
    runs = 2 if quick else task.runs
    rows = []
    for policy_name, (policy, parameters) in baseline_policies(task, quick, search_cache).items():
        s = Summary.of(measure(policy, task, runs))
        rows.append({"task": task.name, "policy": policy_name, "score": s.mean, "ci95": s.ci95,
                     "runs": runs, "parameters": parameters, "fingerprint": fingerprint(task),
                     "quick": quick})
    _merge(Path(path), rows)
    return rows


def _merge(path: Path, rows: list[dict]) -> None:
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        names = {r["task"] for r in rows}
        kept = [r for r in (read_csv(path) if path.exists() else []) if r["task"] not in names]
        merged = sorted(kept + [{k: str(v) for k, v in r.items()} for r in rows],
                        key=lambda r: (r["task"], REFERENCE_POLICIES.index(r["policy"])))
        prov = (f"sacrifice benchmark: the references of the task suite, every baseline on "
                f"every task, each task's own protocol; searches on seed {SEARCH_SEED}; "
                f"commit {commit()}")
        write_atomic(path, csv_text(merged, prov))
    path.with_suffix(".lock").unlink(missing_ok=True)


def references(tasks: Sequence[Task], path: str | Path = REFERENCES, quick: bool = False,
               workers: int | None = None, search_cache: str | None = None,
               progress: bool = True) -> dict[str, dict[str, dict]]:
    """The references of ``tasks``, by task and policy: read from ``path`` where its rows
    were made for the task's current protocol, computed (and added to it) otherwise."""
    from sacrifice_env.points import run_all

    path = Path(path)
    known = _read(path)
    todo = [t for t in tasks if not _complete(known.get(t.name, {}), t, quick)]
    if todo:
        points = [(t.name, str(path.resolve()), quick, search_cache, {t.name: t}) for t in todo]
        run_all(task_references, points, what="reference task", job="benchmark references",
                workers=workers or os.cpu_count() or 1, desc="benchmark references",
                progress=progress)
        known = _read(path)
    return {t.name: known[t.name] for t in tasks}


def _read(path: Path) -> dict[str, dict[str, dict]]:
    out: dict[str, dict[str, dict]] = {}
    for row in read_csv(path) if path.exists() else []:
        out.setdefault(row["task"], {})[row["policy"]] = row
    return out


def _complete(rows: dict[str, dict], task: Task, quick: bool) -> bool:
    return set(rows) == set(REFERENCE_POLICIES) and all(
        r["fingerprint"] == fingerprint(task) and (quick or r["quick"] == "False")
        for r in rows.values())


def normalise(task: Task, refs: dict[str, dict], score: float) -> dict:
    """A raw score against the task's references: the scale's ends and where it falls."""
    zero = float(refs["adaptive"]["score"])
    best_name = max(REFERENCE_POLICIES, key=lambda p: float(refs[p]["score"]))
    best = float(refs[best_name]["score"])
    opt = task.optimum()
    if opt is not None and opt.exact and opt.value > best:
        best_name, best = "optimum", opt.value
    span = best - zero
    return {"adaptive": zero, "best_reference": best_name, "best_reference_score": best,
            "optimum": math.nan if opt is None else opt.value,
            "optimum_exact": "" if opt is None else opt.exact,
            "normalised": (score - zero) / span if span > 1e-9 else math.nan,
            "to_optimum": math.nan if opt is None else score / opt.value}


def score_policy(label: str, policies: Sequence, tasks: Sequence[Task],
                 refs: dict[str, dict[str, dict]], progress: bool = True) -> list[dict]:
    """One row per task for ``policies`` (one, or the training seeds of one policy, whose
    runs are pooled); a task whose robot count a policy does not have is not applicable."""
    from tqdm import tqdm

    rows = []
    for task in tqdm(tasks, desc=label, disable=not progress):
        base = {"task": task.name, "scenario": task.scenario, "metric": task.metric,
                "policy": label}
        try:
            per_seed = [measure(p, task) for p in policies]
        except ValueError as err:  # a learned policy for another N
            rows.append({**base, "score": math.nan, "ci95": math.nan, "runs": 0,
                         "seed_means": "", "note": f"not applicable: {err}",
                         **normalise(task, refs[task.name], math.nan)})
            continue
        pooled = Summary.of(np.concatenate(per_seed))
        rows.append({**base, "score": pooled.mean, "ci95": pooled.ci95,
                     "runs": sum(len(s) for s in per_seed),
                     "seed_means": " ".join(f"{np.mean(s):.4f}" for s in per_seed), "note": "",
                     **normalise(task, refs[task.name], pooled.mean)})
    return rows


def reference_rows(tasks: Sequence[Task], refs: dict[str, dict[str, dict]],
                   policy: str) -> list[dict]:
    """The rows of a reference policy, read from the references."""
    rows = []
    for task in tasks:
        r = refs[task.name][policy]
        rows.append({"task": task.name, "scenario": task.scenario, "metric": task.metric,
                     "policy": policy, "score": float(r["score"]), "ci95": float(r["ci95"]),
                     "runs": int(r["runs"]), "seed_means": "", "note": r["parameters"],
                     **normalise(task, refs[task.name], float(r["score"]))})
    return rows


def print_rows(rows: list[dict]) -> None:
    print(f"{'task':24s} {'measure':8s} {'score':>15s} {'adaptive':>9s} {'best reference':>25s} "
          f"{'normalised':>10s}")
    for r in rows:
        score = "n/a" if math.isnan(r["score"]) else f"{r['score']:.4f} ± {r['ci95']:.4f}"
        best = f"{r['best_reference']} {r['best_reference_score']:.4f}"
        norm = "n/a" if math.isnan(r["normalised"]) else f"{r['normalised']:.3f}"
        print(f"{r['task']:24s} {r['metric']:8s} {score:>15s} {r['adaptive']:9.4f} "
              f"{best:>25s} {norm:>10s}")


# --- the results' table and figure (sacrifice reproduce --steps benchmark) -----------------
GENERALIST_GLOB = "mappo_meanfield_general_seed*.pt"
TASK_TRAINED = "mappo_on_task"
LEARNED_ROWS = ("generalist", TASK_TRAINED)


def task_policies(policies: Path, name: str) -> list[Path]:
    """MAPPO's training seeds on the task ``name`` (``train.sweep --task``) in ``policies``."""
    return sorted((Path(policies) / "tasks").glob(f"mappo_task_{name}_seed*.pt"))


def score_task(label: str, files: list[str], name: str, refs: dict[str, dict]) -> list[dict]:
    """:func:`score_policy` of trained policy ``files`` on one task, in a worker process."""
    import torch

    from train.policy import LearnedPolicy

    torch.set_num_threads(1)
    return score_policy(label, [LearnedPolicy(f) for f in files], [TASKS[name]], {name: refs},
                        progress=False)


def who_sacrifices(task: Task, policies: dict[str, list]) -> list[dict]:
    """On a task of heterogeneous robots: under each policy (a label and its policies, the
    training seeds of one), the share of each kind of robot's steady-state steps spent as
    PL, in PL_dagger and lost, by the robots' r_L factor. It answers "who sacrifices"."""
    from sacrifice_env.state import AgentState

    cfg = task.config
    factors = np.asarray(cfg.r_L_factor)
    rows = []
    for label, members in policies.items():
        occupancy = np.mean([evaluate(p, cfg, task.runs, seed=task.seed).robot_occupancy
                             for p in members], axis=0)
        for f in sorted(set(factors.tolist())):
            kind = occupancy[factors == f]
            rows.append({"task": task.name, "policy": label, "r_L_factor": f,
                         "robots": int((factors == f).sum()),
                         "pl": float(kind[:, AgentState.PL].mean()),
                         "pl_dagger": float(kind[:, AgentState.PL_dagger].mean()),
                         "lost": float(kind[:, AgentState.DR_Lost].mean())})
    return rows


def references_cached(out: Path, quick: bool = False) -> bool:
    """Whether ``out``'s references CSV holds every task's references already (a rebuild
    then only scores the learned policies)."""
    known = _read(out / "benchmark_references.csv")
    return all(_complete(known.get(t.name, {}), t, quick) for t in TASKS.values())


def build(out: Path, quick: bool = False, workers: int | None = None) -> list[dict]:
    """Every reference policy and the learned generalist on every task: ``benchmark.csv``,
    ``benchmark.png`` (the references in ``benchmark_references.csv``). The tasks run in
    local processes, one per core (or ``workers``)."""
    from sacrifice_env.points import run_all

    workers = workers or os.cpu_count() or 1
    tasks = list(TASKS.values())
    tasks_by_name = {t.name: t for t in tasks}
    refs = references(tasks, out / "benchmark_references.csv", quick=quick, workers=workers,
                      search_cache=str((out / "feedback_search.csv").resolve()))
    rows = [row for p in REFERENCE_POLICIES for row in reference_rows(tasks, refs, p)]
    files = sorted((out / "policies").glob(GENERALIST_GLOB))
    points = [("generalist", [str(f) for f in files], t.name, refs[t.name])
              for t in tasks if files]
    # MAPPO trained on a task itself (train.sweep --task), scored on that task only
    trained = {t.name: task_policies(out / "policies", t.name) for t in tasks}
    points += [(TASK_TRAINED, [str(f) for f in found], name, refs[name])
               for name, found in trained.items() if found]
    if points:
        values = run_all(score_task, points, what="task", job="benchmark (learned policies)",
                         workers=workers, desc="learned policies on the tasks")
        rows += [row for task_rows in values for row in task_rows]
    on_tasks = ", ".join(f"{name} {len(found)}" for name, found in trained.items() if found)
    prov = (f"sacrifice reproduce --steps benchmark: every task of sacrifice_env.tasks, "
            f"{'quick: 2 runs a reference' if quick else 'each task its own runs and seed'}; "
            f"generalist = {len(files)} training seeds pooled"
            + (f"; {TASK_TRAINED} = MAPPO trained on the task (seeds: {on_tasks})"
               if on_tasks else "")
            + f"; commit {commit()}")
    write_atomic(out / "benchmark.csv", csv_text(rows, prov))
    _figure(out, rows, tasks)
    # who sacrifices, on the heterogeneous tasks that have a policy trained on them
    from baselines import OptimalFixed
    from train.policy import LearnedPolicy

    shares = []
    for name, found in trained.items():
        task = tasks_by_name[name]
        if not found or task.config.r_L_factor is None:
            continue
        members = {"optimal_fixed": [OptimalFixed()],
                   "feedback": [feedback_from(refs[name]["feedback"]["parameters"])],
                   "generalist": [LearnedPolicy(f) for f in files],
                   TASK_TRAINED: [LearnedPolicy(f) for f in found]}
        shares += who_sacrifices(task, {k: v for k, v in members.items() if v})
    if shares:
        write_atomic(out / "benchmark_who_sacrifices.csv", csv_text(shares, (
            "sacrifice reproduce --steps benchmark: on the heterogeneous tasks with a policy "
            "trained on them, each kind of robot's share of its steady-state steps as PL, in "
            f"PL_dagger and lost, by r_L factor; each task's runs and seed; commit {commit()}")))
    return rows


def _figure(out: Path, rows: list[dict], tasks: Sequence[Task]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = [p for p in (*REFERENCE_POLICIES, *LEARNED_ROWS)
                if any(r["policy"] == p for r in rows)]
    fig, ax = plt.subplots(figsize=(11, 4.5))
    width = 0.8 / len(policies)
    for i, p in enumerate(policies):
        values = [next((r["normalised"] for r in rows if r["policy"] == p and r["task"] == t.name),
                       math.nan) for t in tasks]
        ax.bar(np.arange(len(tasks)) + (i - (len(policies) - 1) / 2) * width,
               np.clip(np.nan_to_num(values, nan=0.0), -2, None), width, label=p)
    ax.axhline(0, color="k", lw=0.8)
    ax.axhline(1, color="k", lw=0.8, ls="--")
    ax.set_xticks(np.arange(len(tasks)), [t.name for t in tasks], rotation=25, ha="right")
    ax.set_ylabel("normalised score (0 = adaptive rule, 1 = best reference)")
    ax.set_ylim(-2.05, 1.3)
    ax.legend(ncol=len(policies), fontsize=8, loc="lower left")
    ax.set_title("The task suite: every baseline and the learned policies (below -2 drawn at -2)")
    save_figure(fig, out / "benchmark.png")
    plt.close(fig)


def readme_section(out: Path) -> list[str]:
    """The "Beyond the paper" part of results/README.md, from ``benchmark.csv``."""
    rows = read_csv(out / "benchmark.csv")
    tasks = [t for t in TASKS.values() if any(r["task"] == t.name for r in rows)]
    policies = [p for p in (*REFERENCE_POLICIES, *LEARNED_ROWS)
                if any(r["policy"] == p for r in rows)]
    lines = [
        "## Beyond the paper: the task suite (`sacrifice benchmark`)",
        "",
        "Raw score (mean productivity on the task's measure, each task's own runs and seed "
        f"{TASKS[tasks[0].name].seed if tasks else ''}) and, in brackets, the normalised score: 0 at the "
        "paper's adaptive rule, 1 at the task's best reference (the best baseline, or the "
        "analytic optimum where it holds exactly). `benchmark.csv` has every number, "
        "`benchmark.png` draws the normalised scores, `sacrifice benchmark --policy P` scores "
        "any policy the same way. Where the adaptive rule is close to the best reference the "
        "scale is short, and a small raw gap is a large normalised one: read both. \"(bound)\" "
        "marks an optimum no strategy reaches (it skips transients, or assumes robots that "
        "know their error); it never sets the 1.",
        "",
        "| task | measure | optimum | " + " | ".join(policies) + " |",
        "|---|---|---|" + "---|" * len(policies),
    ]
    for t in tasks:
        cells = []
        for p in policies:
            r = next((r for r in rows if r["task"] == t.name and r["policy"] == p), None)
            if r is None or r["score"] == "nan":
                cells.append("n/a")
                continue
            norm = "" if r["normalised"] == "nan" else f" ({float(r['normalised']):.2f})"
            cells.append(f"{float(r['score']):.4f}{norm}")
        opt = t.optimum()
        optimum = "—" if opt is None else f"{opt.value:.4f}" + ("" if opt.exact else " (bound)")
        lines.append(f"| `{t.name}` | {t.metric} | {optimum} | " + " | ".join(cells) + " |")
    lines += ["", "Tasks: " + "; ".join(f"`{t.name}`: {t.description}" for t in tasks) + "."]
    return lines + _verdict(rows, tasks) + _who_sacrifices_section(out)


def _who_sacrifices_section(out: Path) -> list[str]:
    path = out / "benchmark_who_sacrifices.csv"
    if not path.exists():
        return []
    rows = read_csv(path)
    lines = []
    for name in dict.fromkeys(r["task"] for r in rows):
        here = [r for r in rows if r["task"] == name]
        factors = sorted({float(r["r_L_factor"]) for r in here})
        lines += ["", f"Who sacrifices on `{name}` (`benchmark_who_sacrifices.csv`): the share "
                      "of each kind of robot's steady-state steps as PL (in PL† after the "
                      "slash), by its r_L factor.", "",
                  "| policy | " + " | ".join(f"r_L × {f:g}" for f in factors) + " |",
                  "|---|" + "---|" * len(factors)]
        for policy in dict.fromkeys(r["policy"] for r in here):
            cells = [next(f"{float(r['pl']):.3f} / {float(r['pl_dagger']):.3f}" for r in here
                          if r["policy"] == policy and float(r["r_L_factor"]) == f)
                     for f in factors]
            lines.append(f"| {policy} | " + " | ".join(cells) + " |")
    return lines


def _verdict(rows: list[dict], tasks: Sequence[Task]) -> list[str]:
    """Where the learned generalist beats the hand rules and where it does not, in words."""
    mine = {r["task"]: r for r in rows if r["policy"] == "generalist" and r["score"] != "nan"}
    if not mine:
        return []

    def names(pred):
        return [f"`{t.name}`" for t in tasks if t.name in mine and pred(mine[t.name])]

    def norm(r):
        return float(r["normalised"]) if r["normalised"] != "nan" else math.nan

    above_best = names(lambda r: norm(r) > 1.0)
    above_zero = names(lambda r: 0.0 < norm(r) <= 1.0)
    below = names(lambda r: norm(r) <= 0.0)
    applicable = len(mine)
    parts = [f"The learned generalist (MAPPO trained on `meanfield` with r_int randomised, "
             f"{applicable} of {len(tasks)} tasks have its robot count):"]
    parts.append(f"above the best reference on {len(above_best)}"
                 + (f" ({', '.join(above_best)})" if above_best else ""))
    parts.append(f"between the adaptive rule and the best reference on {len(above_zero)}"
                 + (f" ({', '.join(above_zero)})" if above_zero else ""))
    parts.append(f"at or below the adaptive rule on {len(below)}"
                 + (f" ({', '.join(below)})" if below else ""))
    lines = ["", parts[0] + " " + "; ".join(parts[1:]) + "."]
    for r in rows:
        if r["policy"] != TASK_TRAINED or r["score"] == "nan":
            continue
        general = next((g for g in rows if g["task"] == r["task"]
                        and g["policy"] == "generalist"), None)
        versus = (f", the generalist {float(general['score']):.4f}" if general is not None
                  and general["score"] != "nan" else "")
        lines += ["", f"MAPPO trained on `{r['task']}` itself ({r['seed_means'].count(' ') + 1} "
                      f"seeds): {float(r['score']):.4f} ± {float(r['ci95']):.4f}, normalised "
                      f"{norm(r):.2f}, against the best reference ({r['best_reference']}) "
                      f"{float(r['best_reference_score']):.4f} and the adaptive rule "
                      f"{float(r['adaptive']):.4f}{versus}."]
    return lines
