"""Adaptive collaborative mode-switching (paper sections 4-5; eqs. 7-8, r_MS = alpha / r_hat)."""

from __future__ import annotations

import math
from numbers import Real

import torch

from sacrifice_env import SwarmConfig

from .base import (LOST, MODE_PL, RATE_ALL, RATE_EFFECTIVE, TIME_FRACTION, Policy, check_obs,
                   own_generator)

RATES = ("all", "effective")

# The alpha (1/s^2) this project's results use per preset: Fig. 4's 0.01 on meanfield, Fig.
# 5c's 1 on paper_abm. Section 6 gives none; its presets take Fig. 4's 0.01
# (experiments.hardware reports 0.1 and 1 beside it).
PAPER_ALPHA = {"meanfield": 0.01, "paper_abm": 1.0, "cylinder10": 0.01, "formation3": 0.01}


class AdaptiveSwitching(Policy):
    """The paper's adaptive rule: a lost DR or a PL switches at rate r_MS = alpha / r_hat.

    In a step of ``dt`` seconds it switches with probability ``1 - exp(-alpha / r_hat * dt)``,
    where ``r_hat`` is its own windowed interaction rate (1/s) from the observation:
    ``rate="all"`` reads ``rate_all`` (every interaction), ``rate="effective"`` reads
    ``rate_effective`` (a DR meeting a PL or PL_dagger). Rarely meeting others makes a robot
    switch sooner: a lost DR that nobody corrects re-localizes itself, and a PL that nobody
    needs goes back to work. ``r_hat = 0`` (no interaction in a full window) means
    r_MS = inf: switch now. Not-lost DRs and PL_dagger robots never switch.

    ``warmup`` (default True) is this project's reading of r_hat before a robot has any
    evidence: while its window has not yet filled (t < tau_window) and it has seen no
    interaction, r_hat = 0 means "no estimate yet", and it keeps its mode. Without it
    (``warmup=False``, DESIGN's rule taken literally), the windowed rate is 0 at t = 0 and
    every initial PL quits in the first step, so the initial configuration would not
    matter, whereas the paper (section 5, Fig. 5c) finds that it still does at high r_int.
    ``warmup="pl"`` holds back only the PLs: a lost DR with r_hat = 0 switches at once, as
    the rule says. This is the reading the section 6 experiments use
    (:mod:`experiments.hardware`): on the effective rate every DR starts with r_hat = 0 (no
    PL around yet), and waiting a whole window would keep the whole swarm lost for tau_window,
    while the formation's initial PL must still survive its first step.

    With r_hat the swarm-wide rate r_int this is eq. (8) with r_MS = alpha / r_int, whose
    steady state is eq. (7) (:func:`sacrifice_env.analytic.adaptive_productivity`).
    ``alpha`` is in 1/s^2 (r_MS and r_hat are both rates, 1/s); the paper uses alpha = 0.01
    in the analysis (Fig. 4) and alpha = 1 in the simulations (Fig. 5).
    """

    name = "adaptive"

    def __init__(self, alpha: float, rate: str = "all", warmup: bool | str = True) -> None:
        valid = isinstance(alpha, Real) and not isinstance(alpha, bool)
        if not valid or not math.isfinite(alpha) or alpha <= 0:
            raise ValueError(f"alpha={alpha!r} out of range: must be a finite float > 0")
        if rate not in RATES:
            raise ValueError(f"rate={rate!r} unknown; valid values: {list(RATES)}")
        if not (isinstance(warmup, bool) or warmup == "pl"):
            raise ValueError(f"warmup={warmup!r} must be True, False or 'pl'")
        self.alpha = float(alpha)
        self.rate = rate
        self.warmup = warmup
        self._column = RATE_ALL if rate == "all" else RATE_EFFECTIVE
        self._alpha_dt: float | None = None
        self._generator: torch.Generator | None = None

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        self._generator = own_generator(generator)
        self._alpha_dt = self.alpha * cfg.dt
        # time_fraction * T is the elapsed time; half a step of slack absorbs float32 rounding
        self._T = cfg.T
        self._window_filled = cfg.window_steps * cfg.dt - 0.5 * cfg.dt

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        check_obs(obs)
        if self._generator is None:
            raise RuntimeError("AdaptiveSwitching.act() called before reset(cfg, B, generator)")
        r_hat = obs[..., self._column]
        # r_hat = 0 gives alpha dt / 0 = inf and a probability of exactly 1, with no warning
        # or NaN (torch divides IEEE-style); expm1 keeps tiny probabilities (huge r_hat) exact.
        p = -torch.expm1(-self._alpha_dt / r_hat)
        # one uniform per robot every step, eligible or not, so the generator advances the
        # same way whatever the swarm does
        u = torch.rand(obs.shape[:2], generator=self._generator, device=self._generator.device)
        eligible = (obs[..., LOST] > 0.5) | (obs[..., MODE_PL] > 0.5)
        if self.warmup:
            no_estimate = (r_hat == 0) & (obs[..., TIME_FRACTION] * self._T < self._window_filled)
            if self.warmup == "pl":
                no_estimate &= obs[..., MODE_PL] > 0.5
            eligible = eligible & ~no_estimate
        return eligible & (u.to(obs.device) < p)

    def __repr__(self) -> str:
        return f"AdaptiveSwitching(alpha={self.alpha!r}, rate={self.rate!r}, warmup={self.warmup!r})"
