"""The learned policies against their targets, in one table of ``results/README.md``.

Each target is checked on the learned tables (``learned_<preset>.csv``, seed 7) and, where
``heldup.csv`` exists, again on the held-up runs (seed 101); it is met only where both
pass. The targets are the learning issue's (#11):

- per-point MAPPO at 0.95 of the analytic optimum or more at every ``meanfield`` point
  (aim 0.98);
- per-point MAPPO no lower than the best simulated baseline's 95% interval at every point
  of ``meanfield`` and of ``paper_abm``;
- the aim of 0.98 and the best baseline's interval on ``meanfield`` again for the same
  per-point MAPPO actors deciding at their robots' own events too
  (:data:`experiments.learned.EVENTS`: trained on the grid of a decision every 2 s, they
  also decide when a robot is first seen lost and when its PL_dagger ends), a row of
  their own beside the targets' MAPPO;
- IPPO at 0.90 of the optimum or more at every ``meanfield`` point, and no collapse on
  ``paper_abm``: no training seed below :data:`COLLAPSE` of the best simulated baseline
  (the issue does not say where a collapse starts; the policies it was written about
  reached 0.005 and 0.013 of the optimum);
- the generalist at 0.90 of the optimum or more at every ``meanfield`` point, and above
  the simulated adaptive rule (its mean) at every point of both presets.

The best simulated baseline at a point is :func:`experiments.learned.best_baseline`, the
reference of the tables' "MAPPO / best sim baseline" column.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sacrifice_env.outputs import read_csv

from .learned import EVENTS, GENERALIST, PRESETS, best_baseline
from .learned import read as read_table

COLLAPSE = 0.5  # a training seed below this fraction of the best simulated baseline


@dataclass(frozen=True)
class Check:
    """One target on one set of runs: ``passed`` of ``points``, and the worst point."""

    passed: int
    points: int
    worst: float  # the worst point's value, in the target's own terms
    worst_r_int: float

    @property
    def met(self) -> bool:
        return self.points > 0 and self.passed == self.points


def _values(table: dict, heldup: list[dict] | None, preset: str, policy: str) -> dict:
    """``{r_int: (mean, [seed means])}`` of ``policy`` on ``preset``: from the table when
    ``heldup`` is None, else from the held-up rows."""
    if heldup is None:
        return {r: (float(row["sim_steady_mean"]), _seeds(row["seed_means"]))
                for (r, s), row in table.items() if s == policy}
    return {float(row["r_int"]): (float(row["heldup_mean"]), _seeds(row["heldup_seed_means"]))
            for row in heldup if row["preset"] == preset and row["policy"] == policy}


def _seeds(text: str) -> list[float]:
    return [float(v) for v in str(text).split()]


# Each score takes (table, r_int, mean, seed means) and gives (value, passed); the worst
# point is the one with the lowest value, or the highest where ``higher_is_better`` is False.
def _optimum(table, r):
    return float(best_baseline(table, r)["optimum"])


def at_least(share: float):
    def score(table, r, mean, seeds):
        return mean / _optimum(table, r), mean / _optimum(table, r) >= share
    return score


def within_best(table, r, mean, seeds):
    """How far below the lower end of the best baseline's 95% interval, as a fraction of
    the optimum (0 where the policy reaches it)."""
    best = best_baseline(table, r)
    low = float(best["sim_steady_mean"]) - float(best["sim_steady_ci95"])
    return max(0.0, low - mean) / _optimum(table, r), mean >= low


def no_collapse(table, r, mean, seeds):
    worst = min(seeds or [mean]) / float(best_baseline(table, r)["sim_steady_mean"])
    return worst, worst >= COLLAPSE


def above_adaptive(table, r, mean, seeds):
    adaptive = float(table[(r, "adaptive")]["sim_steady_mean"])
    return mean / adaptive, mean > adaptive


@dataclass(frozen=True)
class Target:
    text: str
    preset: str
    policy: str
    score: Callable
    measure: str  # what the worst point's value is
    higher_is_better: bool = True


TARGETS = (
    Target("`meanfield` MAPPO at 0.95 of the optimum or more at every point", "meanfield",
           "mappo", at_least(0.95), "worst / optimum"),
    Target("`meanfield` MAPPO at 0.98 of the optimum or more at every point (the aim)",
           "meanfield", "mappo", at_least(0.98), "worst / optimum"),
    Target("`meanfield` MAPPO within or above the best simulated baseline's 95% interval",
           "meanfield", "mappo", within_best, "largest shortfall / optimum", False),
    Target("`meanfield` MAPPO deciding at its robots' events too (`mappo_events`) at 0.98 of "
           "the optimum or more at every point", "meanfield", EVENTS, at_least(0.98),
           "worst / optimum"),
    Target("`meanfield` MAPPO deciding at its robots' events too within or above the best "
           "simulated baseline's 95% interval", "meanfield", EVENTS, within_best,
           "largest shortfall / optimum", False),
    Target("`paper_abm` MAPPO within or above the best simulated baseline's 95% interval",
           "paper_abm", "mappo", within_best, "largest shortfall / optimum", False),
    Target("`meanfield` IPPO at 0.90 of the optimum or more at every point", "meanfield",
           "ippo", at_least(0.90), "worst / optimum"),
    Target(f"`paper_abm` IPPO: no training seed below {COLLAPSE:g} of the best simulated "
           "baseline", "paper_abm", "ippo", no_collapse, "worst seed / best baseline"),
    Target("`meanfield` generalist at 0.90 of the optimum or more at every point",
           "meanfield", GENERALIST, at_least(0.90), "worst / optimum"),
    Target("`meanfield` generalist above the simulated adaptive rule at every point",
           "meanfield", GENERALIST, above_adaptive, "worst / adaptive"),
    Target("`paper_abm` generalist above the simulated adaptive rule at every point",
           "paper_abm", GENERALIST, above_adaptive, "worst / adaptive"),
)


def _check(target: Target, table: dict, values: dict) -> Check | None:
    if not values:
        return None
    scored = {r: target.score(table, r, *values[r]) for r in sorted(values)}
    pick = min if target.higher_is_better else max
    worst = pick(scored, key=lambda r: scored[r][0])
    return Check(sum(ok for _, ok in scored.values()), len(scored), scored[worst][0], worst)


def checks(tables: dict[str, dict], heldup: list[dict] | None = None) -> list[tuple[Target, Check | None]]:
    """Every target of ``TARGETS`` with its check on the tables (``heldup`` None) or on the
    held-up rows; ``tables`` maps a preset to :func:`experiments.learned.read`'s table.
    A target whose policies or preset are missing has the check None."""
    out = []
    for target in TARGETS:
        table = tables.get(target.preset)
        values = {} if table is None else _values(table, heldup, target.preset, target.policy)
        out.append((target, _check(target, table, values)))
    return out


def _cell(check: Check | None, measure: str) -> str:
    if check is None:
        return "-"
    return (f"{check.passed} of {check.points} points; {measure} {check.worst:.3f} "
            f"(r_int {check.worst_r_int:g})")


def readme_section(out: Path) -> list[str]:
    """The scorecard part of results/README.md: every target, on the tables and on the
    held-up runs, and whether it is met."""
    tables = {p: read_table(out, p) for p in PRESETS if (out / f"learned_{p}.csv").exists()}
    if not tables:
        return []
    heldup_path = out / "heldup.csv"
    heldup = read_csv(heldup_path) if heldup_path.exists() else None
    on_table = checks(tables)
    on_heldup = checks(tables, heldup) if heldup is not None else [(t, None) for t in TARGETS]
    lines = ["## Learned policies against their targets", "",
             "Each target on the learned tables (seed 7) and on the held-up runs "
             "(`heldup.csv`, seed 101), met only where both pass. A shortfall is how far "
             "the policy is below the lower end of the best simulated baseline's 95% "
             "interval, as a fraction of the optimum (0 where it reaches it). The sections "
             "below measure why the targets that are not met are not.", "",
             "| target | tables | held up | met |", "|---|---|---|---|"]
    for (target, table), (_, held) in zip(on_table, on_heldup):
        met = (table is not None and table.met and (heldup is None or (held is not None and held.met)))
        lines.append(f"| {target.text} | {_cell(table, target.measure)} | "
                     f"{_cell(held, target.measure)} | {'yes' if met else 'no'} |")
    from .observations import gossip_targets

    beyond = gossip_targets(out)  # "" without the observations step's rows
    return lines + (["", beyond + " See \"More observations\"."] if beyond else [])
