"""A baseline restricted to a learned policy's decision grid (beyond the paper)."""

from __future__ import annotations

import torch

from sacrifice_env import SwarmConfig

from .base import Policy


class DecisionGrid:
    """Which calls of ``act`` decide: the first after :meth:`restart`, then every ``every``
    calls. Shared by :class:`OnGrid` and :class:`train.policy.ActorPolicy`, so that a
    baseline on the grid and a learned policy decide at the same steps."""

    def __init__(self, every: int) -> None:
        if not isinstance(every, int) or isinstance(every, bool) or every < 1:
            raise ValueError(f"every={every!r} out of range: must be an int >= 1 (steps)")
        self.every = every
        self._calls = 0

    def restart(self) -> None:
        self._calls = 0

    def decides(self) -> bool:
        """Whether this call decides (and count it)."""
        calls, self._calls = self._calls, self._calls + 1
        return calls % self.every == 0

    @staticmethod
    def keep(obs: torch.Tensor) -> torch.Tensor:
        """The actions of a step between decisions: nobody switches."""
        return torch.zeros(obs.shape[:2], dtype=torch.bool, device=obs.device)


class OnGrid(Policy):
    """``policy`` deciding only every ``every`` steps, keeping its mode in between.

    The grid is the one :class:`train.policy.ActorPolicy` decides on when trained with an
    action repeat (``--decision-every``), a :class:`DecisionGrid`: the first step after
    ``reset``, then every ``every`` calls of ``act``. ``OnGrid(IndividualSwitching(), 8)``
    on ``meanfield`` (dt = 0.25 s) is individual switching for a robot that may switch only
    every 2 s, the reference for a learned policy below the crossover: its steady state is
    :func:`sacrifice_env.analytic.individual_switching_productivity` with
    ``decision_every=2``. The wrapped policy sees only the decision steps' observations."""

    def __init__(self, policy: Policy, every: int, name: str | None = None) -> None:
        self.grid = DecisionGrid(every)
        self.policy = policy
        self.name = name or f"{policy.name}_grid"
        self.reads_observation = getattr(policy, "reads_observation", True)

    def initial_pl(self, cfg: SwarmConfig):
        return self.policy.initial_pl(cfg)

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        self.policy.reset(cfg, B, generator)
        self.grid.restart()

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy.act(obs) if self.grid.decides() else self.grid.keep(obs)

    def __repr__(self) -> str:
        return f"OnGrid({self.policy!r}, every={self.grid.every})"
