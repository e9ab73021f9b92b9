"""A baseline restricted to a learned policy's decision grid (beyond the paper)."""

from __future__ import annotations

import torch

from sacrifice_env import SwarmConfig

from .base import Policy


class OnGrid(Policy):
    """``policy`` deciding only every ``every`` steps, keeping its mode in between.

    The grid is the one :class:`train.policy.ActorPolicy` decides on when trained with an
    action repeat (``--decision-every``): the first step after ``reset``, then every
    ``every`` calls of ``act``. ``OnGrid(IndividualSwitching(), 8)`` on ``meanfield``
    (dt = 0.25 s) is individual switching for a robot that may switch only every 2 s, the
    reference for a learned policy below the crossover: its steady state is
    :func:`sacrifice_env.analytic.individual_switching_productivity` with
    ``decision_every=2``. The wrapped policy sees only the decision steps' observations."""

    def __init__(self, policy: Policy, every: int, name: str | None = None) -> None:
        if not isinstance(every, int) or isinstance(every, bool) or every < 1:
            raise ValueError(f"every={every!r} out of range: must be an int >= 1 (steps)")
        self.policy = policy
        self.every = every
        self.name = name or f"{policy.name}_grid"
        self.reads_observation = getattr(policy, "reads_observation", True)
        self._calls = 0

    def initial_pl(self, cfg: SwarmConfig):
        return self.policy.initial_pl(cfg)

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        self.policy.reset(cfg, B, generator)
        self._calls = 0

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        calls, self._calls = self._calls, self._calls + 1
        if calls % self.every:
            return torch.zeros(obs.shape[:2], dtype=torch.bool, device=obs.device)
        return self.policy.act(obs)

    def __repr__(self) -> str:
        return f"OnGrid({self.policy!r}, every={self.every})"
