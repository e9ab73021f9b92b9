"""Individual mode-switching (paper section 4, eqs. 4-6): every robot re-localizes alone."""

from __future__ import annotations

import torch

from .base import LOST, MODE_PL, Policy, check_obs


class IndividualSwitching(Policy):
    """A lost DR switches at once (into PL_dagger); a PL switches back to DR at once.

    Nobody ever stays a PL long enough to correct anyone, so a robot's cycle is: not lost
    for ~1/r_L, then tau_p in PL_dagger. Its steady state is eq. (6),
    ``<Pi/N> = r_p / (r_p + r_L)``, r_p = 1 / tau_p
    (:func:`sacrifice_env.analytic.individual_switching_productivity`). The limit
    r_MS -> inf of collaborative switching."""

    name = "individual"

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        check_obs(obs)
        # the lost flag is set only for DR_Lost, so PL_dagger (which cannot switch) never asks
        return (obs[..., LOST] > 0.5) | (obs[..., MODE_PL] > 0.5)
