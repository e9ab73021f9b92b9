"""Pluggable parts of the core: how a dead reckoner's error grows, and who meets whom.

A loss model and an interaction model are chosen by name from the config
(``SwarmConfig.loss``, ``SwarmConfig.interactions``). Each draws its randomness up front
(``draw``), so that one step is a deterministic function of the state and the draws, and
the batched core can be checked against single-swarm runs fed the same draws.

Tensors are batch-first: ``B`` swarms x ``N`` robots.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import torch

if TYPE_CHECKING:
    from .config import SwarmConfig
    from .core import Constants, SwarmState


class LossModel(Protocol):
    """Error growth of dead reckoners between corrections."""

    def draw(self, B: int, generator: torch.Generator) -> torch.Tensor | None:
        """The randomness of one step for B swarms (None when there is none)."""

    def advance(self, state: SwarmState, dr: torch.Tensor, draw: torch.Tensor | None) -> None:
        """Grow, in place, the error of the robots in ``dr`` (B x N bool) by one step."""


class InteractionModel(Protocol):
    """Which pairs of robots interact during one step."""

    def draw(
        self, state: SwarmState, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Events of one step: robot indices ``a``, ``b`` and a ``valid`` mask, each B x M."""


class DeterministicLoss:
    """Paper section 5: the error grows linearly, so a DR is lost exactly tau_L after its
    last correction, whatever its dp0 (the growth speed is dp0-scaled).

    The error stops growing at ``MAX_ERR_OVER_DP0`` * dp0 (gamma = 1 - 3e-7): past that,
    gamma would round to exactly 1 in float32, and the robot is long lost anyway."""

    MAX_ERR_OVER_DP0 = 15.0

    def __init__(self, cfg: SwarmConfig, const: Constants) -> None:
        self._L = cfg.tau_L_steps
        self._thresh = const.err_thresh
        self._max_ratio = self.MAX_ERR_OVER_DP0 / -math.log1p(-cfg.gamma_thresh)

    def draw(self, B: int, generator: torch.Generator) -> None:
        return None

    def advance(self, state: SwarmState, dr: torch.Tensor, draw: None) -> None:
        # every clock ticks; a correction or a switch back to DR restarts it, so it is
        # the time since the last correction for every DR, and only DRs read it
        state.age += 1.0
        # err = err_thresh * (age / tau_L_steps): the true division gives exactly 1 at
        # age == tau_L_steps, so err == err_thresh there, which is not lost (the test is
        # strict) and the crossing falls exactly tau_L after the correction
        ratio = torch.div(state.age, self._L).clamp_(max=self._max_ratio)
        state.err = torch.where(dr, ratio * self._thresh, state.err)


class PoissonLoss:
    """Mean-field loss: a not-lost DR gets lost at rate r_L (memoryless). The error then
    jumps to twice the threshold error, gamma = 1 - (1 - gamma_thresh)^2, and stays there
    until a correction: only the lost flag matters to the dynamics."""

    def __init__(self, cfg: SwarmConfig, const: Constants) -> None:
        self._p = -math.expm1(-cfg.r_L * cfg.dt)
        self._thresh = const.err_thresh
        self._jump = 2.0 * const.err_thresh
        self._N = cfg.N
        self._device = const.err_thresh.device

    def draw(self, B: int, generator: torch.Generator) -> torch.Tensor:
        return torch.rand((B, self._N), generator=generator, device=self._device)

    def advance(self, state: SwarmState, dr: torch.Tensor, draw: torch.Tensor) -> None:
        state.age += 1.0
        newly_lost = dr & (draw < self._p) & (state.err <= self._thresh)
        state.err = torch.where(newly_lost, self._jump, state.err)


class _WellMixed:
    """Events join uniformly random pairs of distinct robots, several per step allowed.

    ``r_int`` may be one rate per swarm (a (B,) tensor) instead of the config's single
    rate, so that a sweep over r_int runs as one batch."""

    def __init__(self, cfg: SwarmConfig, const: Constants, r_int: torch.Tensor | None) -> None:
        self._N = cfg.N
        self._device = const.err_thresh.device
        if r_int is None:
            self._per_step: float | torch.Tensor = cfg.r_int * cfg.dt
        else:
            self._per_step = r_int.to(torch.float64) * cfg.dt
        self._none: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}
        # every ordered pair of distinct robots, so that one draw picks a pair
        first, second = torch.meshgrid(torch.arange(cfg.N), torch.arange(cfg.N), indexing="ij")
        distinct = first != second
        self._pair_a = first[distinct].to(self._device)
        self._pair_b = second[distinct].to(self._device)

    def _counts(self, state: SwarmState, generator: torch.Generator) -> torch.Tensor:
        raise NotImplementedError

    def draw(self, state, generator):
        counts = self._counts(state, generator)
        B = counts.shape[0]
        M = int(counts.max())
        if M == 0:
            if B not in self._none:
                empty = torch.zeros((B, 0), dtype=torch.int64, device=self._device)
                self._none[B] = (empty, empty, empty.to(torch.bool))
            return self._none[B]
        valid = torch.arange(M, device=self._device) < counts.unsqueeze(1)
        # draw pairs for the events that happen only; empty slots hold pair 0, masked out
        slot = valid.view(-1).nonzero().squeeze(1)
        pair = torch.zeros(B * M, dtype=torch.int64, device=self._device)
        pair.index_copy_(0, slot, torch.randint(self._pair_a.shape[0], slot.shape,
                                                generator=generator, device=self._device))
        a = self._pair_a.index_select(0, pair.view(-1)).view(B, M)
        b = self._pair_b.index_select(0, pair.view(-1)).view(B, M)
        return a, b, valid


class PeriodicInteractions(_WellMixed):
    """One event every tau_int exactly (the paper's simulation), the first at t = tau_int.
    The step from t to t + dt holds the events whose times fall in (t, t + dt]."""

    TABLE_STEPS = 1_000_000

    def __init__(self, cfg: SwarmConfig, const: Constants, r_int: torch.Tensor | None) -> None:
        super().__init__(cfg, const, r_int)
        # with one rate, the event counts of every step of an episode are looked up instead
        # of recomputed; very long episodes use the formula rather than hold such a table
        self._table = None
        if r_int is None:
            steps = min(cfg.n_steps, self.TABLE_STEPS)
            self._table = self._formula(torch.arange(steps, device=self._device))

    def _formula(self, t: torch.Tensor) -> torch.Tensor:
        # float64 and a small tolerance so that an event time on a step end counts once
        t = t.to(torch.float64)
        upto = torch.floor((t + 1) * self._per_step + 1e-9)
        before = torch.floor(t * self._per_step + 1e-9)
        return (upto - before).to(torch.int64)

    def _counts(self, state, generator):
        table = self._table
        if table is not None and bool((state.t < table.shape[0]).all()):
            return table[state.t]
        return self._formula(state.t)


class PoissonInteractions(_WellMixed):
    """Events at swarm-wide rate r_int, a Poisson number per step."""

    def _counts(self, state, generator):
        B = state.t.shape[0]
        if isinstance(self._per_step, torch.Tensor):
            lam = self._per_step.to(torch.float32)
        else:
            lam = torch.full((B,), self._per_step, dtype=torch.float32, device=self._device)
        return torch.poisson(lam, generator=generator).to(torch.int64)


LOSS_MODELS: dict[str, type] = {"deterministic": DeterministicLoss, "poisson": PoissonLoss}
INTERACTION_MODELS: dict[str, type] = {
    "periodic": PeriodicInteractions,
    "poisson": PoissonInteractions,
}
