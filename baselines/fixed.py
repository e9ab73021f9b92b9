"""Fixed modes (paper section 4, eqs. 1-2): N_PL robots are PLs for good, the rest DRs."""

from __future__ import annotations

from numbers import Integral

import torch

from sacrifice_env import SwarmConfig

from .base import Policy, check_obs


class FixedModes(Policy):
    """``n_pl`` robots (robots 0 .. n_pl - 1) start as PL and nobody ever switches.

    With basic collaboration its steady state is eq. (2),
    ``<Pi>/N = (1 - f) / (1 + r_L (N - 1) / (2 r_int) / f)``, f = n_pl / N
    (:func:`sacrifice_env.analytic.fixed_mode_productivity`)."""

    name = "fixed"
    reads_observation = False

    def __init__(self, n_pl: int) -> None:
        if not isinstance(n_pl, Integral) or isinstance(n_pl, bool) or n_pl < 0:
            raise ValueError(f"n_pl={n_pl!r} out of range: must be an int >= 0")
        self.n_pl = int(n_pl)

    def initial_pl(self, cfg: SwarmConfig) -> int:
        if self.n_pl > cfg.N:
            raise ValueError(f"n_pl={self.n_pl!r} out of range: must be an int in [0, N={cfg.N}]")
        return self.n_pl

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        check_obs(obs)
        return torch.zeros(obs.shape[:2], dtype=torch.bool, device=obs.device)

    def __repr__(self) -> str:
        return f"FixedModes(n_pl={self.n_pl})"
