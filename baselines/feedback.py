"""A feedback rule on the effective interaction rate: a baseline beyond the paper.

The paper's adaptive rule sets a switching *rate* from the windowed rate. This rule uses
the effective rate (a DR's meetings with PL or PL_dagger robots, a PL's meetings with DRs)
as feedback on how many PLs are around, with two thresholds:

- a lost DR switches, at ``switch_rate`` per second, only while its ``rate_effective`` is
  below ``dr_below``: if PLs are rare, it becomes one; if they are common, it waits to be
  corrected;
- a PL switches back, at the same rate, only while its own ``rate_effective`` is below
  ``pl_below``: a PL that meets few DRs is not needed.

``dr_below = pl_below = inf`` with a large rate is individual switching; ``pl_below = 0``
never lets a PL go (PLs accumulate). The three parameters are found per scenario by
:func:`search` (a documented grid search on its own seeds), as ``OptimalFixed`` takes its
N_PL from the scenario's r_int: it is a tuned reference, not a rule that adapts to r_int.
:func:`search_all` finds one parameter set for several scenarios (every r_int of a sweep,
say) by its worst ratio to their references: a rule that, like the paper's adaptive rule,
does not know r_int.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from numbers import Real

import torch

from sacrifice_env import SwarmConfig

from .base import LOST, MODE_PL, RATE_EFFECTIVE, Policy, check_obs, own_generator


def check_rate(name: str, value, allow_inf: bool = False) -> float:
    """``value`` as a float: a finite float > 0, or with ``allow_inf`` a float >= 0 (inf
    allowed, a threshold that is never reached); else ValueError naming ``name``."""
    ok = isinstance(value, Real) and not isinstance(value, bool) and not math.isnan(value)
    ok = ok and (value >= 0 if allow_inf else value > 0 and math.isfinite(value))
    if not ok:
        allowed = "a float >= 0 (inf allowed)" if allow_inf else "a finite float > 0"
        raise ValueError(f"{name}={value!r} out of range: must be {allowed}")
    return float(value)


class FeedbackSwitching(Policy):
    """``FeedbackSwitching(switch_rate, dr_below, pl_below)``: rates in 1/s.

    In a step of ``dt`` an eligible robot (a lost DR whose ``rate_effective < dr_below``,
    or a PL whose ``rate_effective < pl_below``) switches with probability
    ``1 - exp(-switch_rate * dt)``."""

    name = "feedback"

    def __init__(self, switch_rate: float, dr_below: float, pl_below: float) -> None:
        self.switch_rate = check_rate("switch_rate", switch_rate)
        self.dr_below = check_rate("dr_below", dr_below, allow_inf=True)
        self.pl_below = check_rate("pl_below", pl_below, allow_inf=True)
        self._p: torch.Tensor | float | None = None
        self._generator: torch.Generator | None = None

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        self._generator = own_generator(generator)
        self._p = -math.expm1(-self.switch_rate * cfg.dt)
        self._dr, self._pl = self.dr_below, self.pl_below

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        check_obs(obs)
        if self._generator is None:
            raise RuntimeError("FeedbackSwitching.act() called before reset(cfg, B, generator)")
        rate = obs[..., RATE_EFFECTIVE]
        eligible = ((obs[..., LOST] > 0.5) & (rate < self._dr)) | (
            (obs[..., MODE_PL] > 0.5) & (rate < self._pl))
        u = torch.rand(obs.shape[:2], generator=self._generator, device=self._generator.device)
        return eligible & (u.to(obs.device) < self._p)

    def __repr__(self) -> str:
        return (f"FeedbackSwitching(switch_rate={self.switch_rate!r}, dr_below={self.dr_below!r}, "
                f"pl_below={self.pl_below!r})")


class _Grid(FeedbackSwitching):
    """Many parameter sets at once: swarm b uses set ``b // runs`` (for :func:`search`)."""

    def __init__(self, sets: list[tuple[float, float, float]], runs: int) -> None:
        super().__init__(1.0, 0.0, 0.0)
        columns = torch.tensor(sets, dtype=torch.float64).repeat_interleave(runs, dim=0)
        self._rates, self._dr_col, self._pl_col = columns.T

    def reset(self, cfg, B, generator=None):
        super().reset(cfg, B, generator)
        self._p = (-torch.expm1(-self._rates * cfg.dt)).to(torch.float32).view(-1, 1)
        self._dr = self._dr_col.to(torch.float32).view(-1, 1)
        self._pl = self._pl_col.to(torch.float32).view(-1, 1)


# The grid of :func:`search`. Thresholds are counts within the window (divided by the
# window's length to give rates): 0 is "never", inf "always"; geometric in between, up to
# the counts of r_int = 100/s (a robot meets about 2 r_int / N others a second).
SWITCH_RATES = (0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 4.0)
COUNTS = (0.0, 0.5, 1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, math.inf)


@dataclass(frozen=True)
class SearchResult:
    policy: FeedbackSwitching
    score: float  # the search's metric of the best set in its confirming runs
    candidates: int  # parameter sets tried
    metric: str = "steady"  # "steady" (last half of the episode) or "episode" (all of it)


METRICS = ("steady", "episode")


def search(cfg: SwarmConfig, runs: int = 4, top: int = 12, confirm_runs: int = 32,
           seed: int = 1000, chunk: int = 2048, metric: str = "steady",
           switch_rates: tuple[float, ...] | None = None,
           counts: tuple[float, ...] | None = None) -> SearchResult:
    """The best (switch_rate, dr_below, pl_below) on ``cfg`` by ``metric``: the
    steady-state productivity (the last half of the episode, as the well-mixed tables) or
    the whole episode's (as section 6's).

    Every set of the grid ``switch_rates x counts x counts`` (thresholds as counts in the
    window; by default ``SWITCH_RATES`` and ``COUNTS``) runs ``runs`` swarms (one
    batch of many sets at a time, seed ``seed``); the ``top`` best are run again on
    ``confirm_runs`` swarms with seed ``seed + 1``, and the best of those is returned. The
    seeds are the search's own, so an evaluation with another seed is an independent
    measurement of the chosen rule."""
    return search_all([cfg], [1.0], runs, top, confirm_runs, seed, chunk, metric,
                      switch_rates, counts)


def search_all(cfgs: list[SwarmConfig], scales: list[float], runs: int = 4, top: int = 12,
               confirm_runs: int = 32, seed: int = 1000, chunk: int = 2048,
               metric: str = "steady", switch_rates: tuple[float, ...] | None = None,
               counts: tuple[float, ...] | None = None) -> SearchResult:
    """One rule for several scenarios: :func:`search` with a set's score the worst over
    ``cfgs`` of its mean ``metric`` divided by that scenario's ``scales`` entry (its
    optimum, say, so that the rule with the highest floor of ratios wins). Thresholds are
    counts in the window of the first config, turned into rates (1/s) that every config
    then uses. With one config and a scale of 1 this is :func:`search`."""
    if metric not in METRICS:
        raise ValueError(f"metric={metric!r} unknown: must be one of {METRICS}")
    cfgs, scales = list(cfgs), list(scales)
    if not cfgs:
        raise ValueError("cfgs=[] out of range: must hold at least one SwarmConfig")
    if len(scales) != len(cfgs):
        raise ValueError(f"scales has {len(scales)} entries: must have one per config "
                         f"({len(cfgs)})")
    for value in scales:
        if isinstance(value, bool) or not (isinstance(value, Real) and math.isfinite(value)
                                           and value > 0):
            raise ValueError(f"scales entry {value!r} out of range: must be a finite float > 0")
    rates = SWITCH_RATES if switch_rates is None else switch_rates
    counts = COUNTS if counts is None else counts
    window = cfgs[0].window_steps * cfgs[0].dt
    sets = [(r, d / window, p / window) for r, d, p in itertools.product(rates, counts, counts)]
    if not sets:
        raise ValueError("switch_rates and counts must not be empty")

    def worst(candidates, n, seed_, batch):
        per_cfg = [_means(cfg, candidates, n, seed_, batch, metric) for cfg in cfgs]
        return [min(means[i] / scale for means, scale in zip(per_cfg, scales))
                for i in range(len(candidates))]

    scores = worst(sets, runs, seed, chunk)
    order = sorted(range(len(sets)), key=lambda i: -scores[i])[:top]
    best = [sets[i] for i in order]
    # the confirming runs of all the best sets are one batch
    confirmed = worst(best, confirm_runs, seed + 1, len(best) * confirm_runs)
    k = max(range(len(best)), key=lambda i: confirmed[i])
    return SearchResult(FeedbackSwitching(*best[k]), confirmed[k], len(sets), metric)


def _means(cfg: SwarmConfig, sets: list[tuple[float, float, float]], runs: int, seed: int,
           chunk: int, metric: str) -> list[float]:
    """Each set's mean ``metric`` over ``runs`` swarms, about ``chunk`` swarms a batch."""
    from sacrifice_env.evaluate import evaluate

    per_set = max(1, chunk // runs)
    means = []
    for start in range(0, len(sets), per_set):
        part = sets[start:start + per_set]
        value = getattr(evaluate(_Grid(part, runs), cfg, len(part) * runs, seed=seed), metric)
        means += [float(v) for v in torch.as_tensor(value).view(len(part), runs).mean(dim=1)]
    return means
