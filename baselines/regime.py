"""A rule that reads its regime from a long view of the interaction rate (beyond the paper).

Below the crossover individual switching is the optimum, above it a pool of PLs. A rule that
does not know r_int can estimate it: a robot meets the others at 2 r_int / N, so
``r_hat = rate_all_memory * N / 2``. :class:`RegimeSwitching` needs the two observation
columns beyond the paper's (``observe_corrective=True`` and ``tau_memory``), or, with
``estimate="window"``, reads the paper's columns alone (``r_hat = rate_all * N / 2``, from
the 200 s window) and drops the hedge below: the only count of PLs met there,
``rate_effective``, also counts PL_dagger robots, most of the swarm under individual
switching, so a hedge on it keeps nearly every lost DR waiting (0.29-0.52 of the optimum
at ``meanfield`` r_int 0.3-1 with the crossover at 0.837, 32 runs a point, measured):

- where ``r_hat`` is below ``crossover``, it switches individually, with a hedge: a lost DR
  switches, at ``switch_rate`` per second, only while it met no PL in its window
  (``rate_corrective`` = 0), and a PL switches back at that rate. A robot that misreads the
  regime inside a pool of PLs so waits to be corrected instead of going to PL_dagger;
- where it is above, the feedback rule (:class:`FeedbackSwitching`) of the ``pools`` entry
  whose r_int is nearest ``r_hat`` (in log r_int), as that rule is, on ``rate_effective``.
  Its lost DRs count PL_dagger robots as PLs, which is what stops a pool from growing
  without bound: from the all-DR start, a rule that counted PLs alone would see none for
  the first tau_p and send nearly every lost DR to PL_dagger, and at large r_int its PLs,
  who meet many DRs, would never leave (0.68 of the optimum at r_int = 100, measured).

``pools`` maps r_int values to feedback rules (the tables' searched rules above the
crossover, say); nothing in it is searched for this rule.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch

from sacrifice_env import SwarmConfig

from .base import LOST, MODE_PL, RATE_ALL, RATE_EFFECTIVE, Policy, check_obs, own_generator
from .feedback import FeedbackSwitching, check_rate

NEEDS = ("rate_corrective", "rate_all_memory")
ESTIMATES = ("memory", "window")  # where r_hat and the hedge come from


class RegimeSwitching(Policy):
    """``RegimeSwitching(pools, crossover, switch_rate=4.0, estimate="memory")``: ``pools``
    a non-empty ``{r_int: FeedbackSwitching}``, ``crossover`` an r_int (1/s), ``switch_rate``
    the individual mode's rate (1/s), ``estimate`` one of ``ESTIMATES``: ``"memory"`` reads
    ``NEEDS``, ``"window"`` the paper's columns only."""

    name = "regime"

    def __init__(self, pools: Mapping[float, FeedbackSwitching], crossover: float,
                 switch_rate: float = 4.0, estimate: str = "memory") -> None:
        if not isinstance(pools, Mapping) or not pools:
            raise ValueError(f"pools={pools!r}: must be a non-empty mapping of r_int to "
                             f"FeedbackSwitching")
        for r_int, rule in pools.items():
            check_rate("pools' r_int", r_int)
            if not isinstance(rule, FeedbackSwitching):
                raise ValueError(f"pools[{r_int!r}]={rule!r}: must be a FeedbackSwitching")
        self.pools = dict(sorted((float(r), rule) for r, rule in pools.items()))
        self.crossover = check_rate("crossover", crossover)
        self.switch_rate = check_rate("switch_rate", switch_rate)
        if estimate not in ESTIMATES:
            raise ValueError(f"estimate={estimate!r}: must be one of {ESTIMATES}")
        self.estimate = estimate
        self._generator: torch.Generator | None = None

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        if self.estimate == "memory":
            missing = [name for name in NEEDS if name not in cfg.obs_fields]
            if missing:
                raise ValueError(f"RegimeSwitching reads {list(NEEDS)}; this config has no "
                                 f"{missing}: give it observe_corrective=True and tau_memory, "
                                 f"or read the paper's columns with estimate='window'")
            self._corrective = cfg.obs_fields.index("rate_corrective")
            self._memory = cfg.obs_fields.index("rate_all_memory")
        else:
            self._corrective, self._memory = None, RATE_ALL  # no hedge
        self._generator = own_generator(generator)
        self._half_n = cfg.N / 2.0
        rates = torch.tensor(list(self.pools), dtype=torch.float64)
        self._edges = (rates[1:] * rates[:-1]).sqrt().to(torch.float32)  # geometric midpoints
        rules = list(self.pools.values())
        self._rates = torch.tensor([r.switch_rate for r in rules], dtype=torch.float32)
        self._p = torch.tensor([-math.expm1(-r.switch_rate * cfg.dt) for r in rules])
        self._dr = torch.tensor([r.dr_below for r in rules], dtype=torch.float32)
        self._pl = torch.tensor([r.pl_below for r in rules], dtype=torch.float32)
        self._p_individual = -math.expm1(-self.switch_rate * cfg.dt)

    def _who_switches(self, obs: torch.Tensor):
        """(individual, feedback, pool): the robots the individual mode would switch at
        ``switch_rate``, those the feedback rule of pool ``pool`` (an index into ``pools``)
        would switch at its rate, each robot's pool."""
        check_obs(obs)
        if self._generator is None:
            raise RuntimeError("RegimeSwitching called before reset(cfg, B, generator)")
        device = obs.device
        r_hat = obs[..., self._memory] * self._half_n
        pool = torch.bucketize(r_hat, self._edges.to(device))
        lost, pl = obs[..., LOST] > 0.5, obs[..., MODE_PL] > 0.5
        below = r_hat < self.crossover
        hedged = lost if self._corrective is None else lost & (obs[..., self._corrective] == 0)
        individual = below & (hedged | pl)
        effective = obs[..., RATE_EFFECTIVE]
        feedback = ((lost & (effective < self._dr.to(device)[pool]))
                    | (pl & (effective < self._pl.to(device)[pool])))
        return individual, feedback & ~below, pool

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        individual, feedback, pool = self._who_switches(obs)
        u = torch.rand(obs.shape[:2], generator=self._generator,
                       device=self._generator.device).to(obs.device)
        return ((individual & (u < self._p_individual))
                | (feedback & (u < self._p.to(obs.device)[pool])))

    def rates(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, N) float32: each robot's switching rate (1/s) under this rule, 0 where it
        keeps its mode; :meth:`act` switches with probability 1 - exp(-rate dt) a step.
        Needs :meth:`reset` (for the config's columns and N), not its generator's draws."""
        individual, feedback, pool = self._who_switches(obs)
        rates = torch.where(feedback, self._rates.to(obs.device)[pool], 0.0)
        return rates.masked_fill_(individual, self.switch_rate)

    def __repr__(self) -> str:
        return (f"RegimeSwitching(pools={self.pools!r}, crossover={self.crossover!r}, "
                f"switch_rate={self.switch_rate!r}, estimate={self.estimate!r})")
