"""Optimal fixed modes (paper section 4, eq. 3): the best number of permanent PLs."""

from __future__ import annotations

import torch

from sacrifice_env import SwarmConfig, analytic

from .base import Policy, check_obs


class OptimalFixed(Policy):
    """Fixed modes with N_PL from eq. (3), rounded to the better neighbouring integer by eq. (2).

    Eq. (3) gives the continuous optimum
    ``f* = r_L (N - 1) / (2 r_int) (-1 + sqrt(1 + 2 r_int / ((N - 1) r_L)))``; the policy takes
    floor or ceil of ``N f*`` (at least 1, at most N - 1), whichever eq. (2) rates higher
    (:func:`sacrifice_env.analytic.optimal_fixed_n_pl`). Eqs. (2)-(3) assume basic
    collaboration and memoryless loss and interactions (the ``meanfield`` preset); under
    other configs the count is still eq. (3)'s, but no longer necessarily the best.
    Under ``r_int_schedule`` (changing regimes) it is the integer N_PL of the best
    duration-weighted eq. (2) over the schedule's pieces
    (:func:`sacrifice_env.analytic.piecewise_fixed_n_pl`). With robots of their own loss
    rates (``r_L_factor``) it names the PLs: those that get lost fastest, as many as
    eq. (2) for heterogeneous robots rates best
    (:func:`sacrifice_env.analytic.heterogeneous_fixed_optimum`)."""

    name = "optimal_fixed"
    reads_observation = False

    def initial_pl(self, cfg: SwarmConfig) -> int | tuple[int, ...]:
        if cfg.r_L_factor is not None:
            if cfg.r_int_schedule is not None:
                raise ValueError("optimal_fixed has no rule for r_L_factor with r_int_schedule")
            return analytic.heterogeneous_fixed_optimum(cfg.r_L_per_agent, cfg.r_int)[1]
        if cfg.r_int_schedule is not None:
            return analytic.piecewise_fixed_n_pl(cfg.N, cfg.r_L, cfg.r_int_pieces())
        return int(analytic.optimal_fixed_n_pl(cfg.N, cfg.r_L, cfg.r_int))

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        check_obs(obs)
        return torch.zeros(obs.shape[:2], dtype=torch.bool, device=obs.device)
