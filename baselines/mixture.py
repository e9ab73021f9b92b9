"""Two rules in one swarm (beyond the paper): a share of the robots follows one, the rest the
other.

A rule that does not know r_int reads the regime from its own observations, and near the
crossover its estimate puts some robots on each side: some switch individually, some keep a
pool of PLs. :class:`Mixture` fixes that split by hand, so that its cost can be measured
apart from how a rule arrives at it (``experiments.mix``).
"""

from __future__ import annotations

import math
from numbers import Real

import torch

from sacrifice_env import SwarmConfig

from .base import Policy, own_generator


def check_share(share) -> float:
    """``share`` as a float, or ValueError unless it is a number (not a bool) in [0, 1]."""
    ok = isinstance(share, Real) and not isinstance(share, bool) and math.isfinite(share)
    if not ok or not 0.0 <= share <= 1.0:
        raise ValueError(f"share={share!r} out of range: must be a float in [0, 1]")
    return float(share)


class Mixture(Policy):
    """``Mixture(first, second, share)``: at every reset each robot of each swarm is given,
    independently with probability ``share``, to ``first``, else to ``second``, for the whole
    episode. Both rules see the whole observation and act; each robot takes its own rule's
    action.

    The assignment is drawn from the reset's generator (B x N uniforms) before either rule
    draws anything. Neither rule may set the initial configuration (``initial_pl``): which
    robots start as PLs would then depend on the split."""

    name = "mixture"

    def __init__(self, first: Policy, second: Policy, share: float) -> None:
        for label, policy in (("first", first), ("second", second)):
            if not isinstance(policy, Policy):
                raise ValueError(f"{label}={policy!r}: must be a baselines.Policy")
        self.first, self.second, self.share = first, second, check_share(share)
        self.reads_observation = first.reads_observation or second.reads_observation
        self._first_robots: torch.Tensor | None = None

    def initial_pl(self, cfg: SwarmConfig):
        for policy in (self.first, self.second):
            if policy.initial_pl(cfg) is not None:
                raise ValueError(f"{policy!r} sets the initial PLs: a Mixture takes only rules "
                                 f"that keep the config's")
        return None

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        generator = own_generator(generator)
        u = torch.rand(B, cfg.N, generator=generator, device=generator.device)
        self._first_robots = u < self.share
        self.first.reset(cfg, B, generator)
        self.second.reset(cfg, B, generator)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        if self._first_robots is None:
            raise RuntimeError("Mixture.act() called before reset(cfg, B, generator)")
        if tuple(obs.shape[:2]) != tuple(self._first_robots.shape):
            raise ValueError(f"obs is for {tuple(obs.shape[:2])} (swarms, robots): the last "
                             f"reset was for {tuple(self._first_robots.shape)}")
        first, second = self.first.act(obs), self.second.act(obs)
        return torch.where(self._first_robots.to(obs.device), first, second)

    def __repr__(self) -> str:
        return f"Mixture({self.first!r}, {self.second!r}, share={self.share!r})"
