"""One evaluation harness for baselines, learned policies and the mean-field model.

:func:`evaluate` runs ``runs`` swarms of one config in a single batch under a policy that
acts on batched observations (``policy.act(obs) -> switch``, see ``baselines.Policy``) and
reports each run's productivity <Pi/N> over the whole episode and in steady state (the
time average over the last half of the episode, the fair comparison with the mean-field
steady state). :func:`predict` gives the mean-field steady state of the baseline families.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy import stats
from tqdm import tqdm

from . import analytic
from .config import SwarmConfig
from .core import AgentState, Simulator


@dataclass(frozen=True)
class Summary:
    """Mean, sample standard deviation and 95% confidence half-width (Student t) over runs."""

    mean: float
    std: float
    ci95: float

    @classmethod
    def of(cls, values: np.ndarray) -> Summary:
        n = len(values)
        std = float(np.std(values, ddof=1)) if n > 1 else math.nan
        half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n) if n > 1 else math.nan
        return cls(float(np.mean(values)), std, half)


@dataclass(frozen=True)
class EvalResult:
    """Per-run productivity of one evaluation, and its mean time series."""

    policy: str
    config: SwarmConfig
    seed: int
    episode: np.ndarray  # (runs,) <Pi/N> over the whole episode
    steady: np.ndarray  # (runs,) <Pi/N> over the last half of the episode
    nl_fraction: np.ndarray  # (n_steps,) fraction DR_NotLost after each step, mean over runs
    # (N, 4) fraction of each robot's steps in each AgentState over the last half, all runs
    # together (a failed robot counts in the state it keeps)
    robot_occupancy: np.ndarray | None = None
    # (N + 1,) fraction of the swarm-steps of the last half with 0, 1, ..., N robots in PL,
    # all runs together: how large the pool of PLs is and how much it fluctuates
    pl_count: np.ndarray | None = None

    @property
    def steady_occupancy(self) -> np.ndarray:
        """(4,) fraction of robot-steps in each AgentState over the last half."""
        return self.robot_occupancy.mean(axis=0)

    @property
    def runs(self) -> int:
        return len(self.episode)

    @property
    def episode_summary(self) -> Summary:
        return Summary.of(self.episode)

    @property
    def steady_summary(self) -> Summary:
        return Summary.of(self.steady)

    def as_dict(self) -> dict:
        e, s = self.episode_summary, self.steady_summary
        return {
            "policy": self.policy, "runs": self.runs, "seed": self.seed,
            "episode_mean": e.mean, "episode_std": e.std, "episode_ci95": e.ci95,
            "steady_mean": s.mean, "steady_std": s.std, "steady_ci95": s.ci95,
        }


def evaluate(
    policy,
    config: SwarmConfig,
    runs: int,
    seed: int = 0,
    *,
    initial_pl: torch.Tensor | None = None,
    r_int: Sequence[float] | torch.Tensor | None = None,
    device: str | torch.device = "cpu",
    progress: bool = False,
) -> EvalResult:
    """Run ``runs`` swarms of ``config`` in one batch under ``policy``.

    The policy's own initial configuration (``policy.initial_pl(config)``) replaces the
    config's; ``initial_pl`` (runs x N bool) gives one initial configuration per run
    instead, and ``r_int`` one interaction rate per run (a vectorized sweep). The
    simulation draws from a generator seeded with ``seed``, the policy from one seeded with
    ``seed + 1``, so a policy's randomness never shifts the environment's.
    """
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise ValueError(f"runs={runs!r} out of range: must be an int >= 1")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed={seed!r} out of range: must be an int >= 0")
    own = policy.initial_pl(config) if hasattr(policy, "initial_pl") else None
    if own is not None:
        config = config.replace(initial_pl=own)
    sim = Simulator(config, device, r_int=r_int)
    env_gen = torch.Generator(device=sim.device).manual_seed(seed)
    # placements (spatial model) are drawn first, so a given initial_pl changes nothing else
    state = sim.init(runs, env_gen, initial_pl)
    policy_gen = torch.Generator(device=sim.device).manual_seed(seed + 1)
    policy.reset(config, runs, policy_gen)

    n, half = config.n_steps, config.n_steps // 2
    nl_fraction = torch.zeros(n, dtype=torch.float64, device=sim.device)
    late = torch.zeros(runs, dtype=torch.float64, device=sim.device)
    occupancy = torch.zeros((config.N, len(AgentState)), dtype=torch.float64, device=sim.device)
    states = torch.arange(len(AgentState), device=sim.device)
    pl_count = torch.zeros(config.N + 1, dtype=torch.float64, device=sim.device)
    code = sim.agent_state(state)
    unfilled = None
    if not getattr(policy, "reads_observation", True):
        unfilled = torch.empty((runs, config.N, config.obs_dim), device=sim.device)
    steps = tqdm(range(n), desc=getattr(policy, "name", "policy"), unit="step", leave=False,
                 disable=not progress, mininterval=0.5)
    with torch.inference_mode():
        for k in steps:
            obs = sim.observe(state, code) if unfilled is None else unfilled
            switch = policy.act(obs)
            result = sim.step(state, switch, env_gen)
            code = result.code
            working = code == AgentState.DR_NotLost
            if config.fails:  # a failed robot keeps its state but does no work
                working &= ~state.failed
            frac = working.to(torch.float64).mean(dim=1)
            nl_fraction[k] = frac.mean()
            if k >= half:
                late += frac
                occupancy += (code.unsqueeze(-1) == states).sum(dim=0)
                pl_count += torch.bincount((code == AgentState.PL).sum(dim=1),
                                           minlength=config.N + 1)
        episode = sim.productivity(state).mean(dim=1)
    return EvalResult(
        policy=getattr(policy, "name", type(policy).__name__),
        config=config,
        seed=seed,
        episode=episode.cpu().numpy(),
        steady=(late / (n - half)).cpu().numpy(),
        nl_fraction=nl_fraction.cpu().numpy(),
        robot_occupancy=(occupancy / occupancy.sum(dim=1, keepdim=True)).cpu().numpy(),
        pl_count=(pl_count / pl_count.sum()).cpu().numpy(),
    )


def predict(policy, config: SwarmConfig) -> float:
    """The mean-field steady-state <Pi/N> of a baseline on ``config`` (basic collaboration):
    eq. (2) for fixed modes, eq. (6) for individual switching, eq. (7) with
    r_ms = alpha / r_int for the adaptive rule (the paper's analytic adaptive scheme)."""
    name = getattr(policy, "name", None)
    c = config
    if c.r_int_schedule is not None and name != "individual":
        raise ValueError(
            f"no mean-field steady state for policy {name!r} under r_int_schedule: each "
            "change of regime starts a transient (analytic.piecewise_optimum bounds them all)"
        )
    if name in ("fixed", "optimal_fixed"):
        n_pl = policy.initial_pl(c)
        if c.r_L_factor is not None:  # heterogeneous robots: which robots are PLs matters
            pl = np.zeros(c.N, dtype=bool)
            pl[list(c.replace(initial_pl=n_pl).initial_pl_indices)] = True
            return analytic.heterogeneous_fixed_productivity(c.r_L_per_agent, pl, c.r_int)
        n_pl = len(n_pl) if isinstance(n_pl, tuple) else n_pl
        return float(analytic.fixed_mode_productivity(c.N, n_pl, c.r_L, c.r_int))
    if name == "individual":
        if c.heterogeneous:
            return analytic.heterogeneous_individual_productivity(c.r_L_per_agent,
                                                                  c.tau_p_per_agent)
        return float(analytic.individual_switching_productivity(c.r_L, c.tau_p))
    if c.heterogeneous:
        raise ValueError(f"no mean-field prediction for policy {name!r} with heterogeneous "
                         "robots (eq. 7 assumes one r_L and one tau_p)")
    if name == "adaptive":
        return float(analytic.adaptive_productivity(c.N, c.r_L, c.r_int, c.tau_p, policy.alpha))
    raise ValueError(f"no mean-field prediction for policy {name!r}")
