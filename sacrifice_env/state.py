"""The data of the simulation: the robots' states, the swarm state, one step's draws and
results, and the observation's layout. :mod:`.core` computes with them and :mod:`.models`
(the loss and interaction models) reads and writes them; both import them from here, so
neither imports the other's module for its types."""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum

import torch

# Internal modes; the four-valued AgentState adds the lost flag of dead reckoners.
DR, PL_DAGGER, PL = 0, 1, 2


class AgentState(IntEnum):
    """A robot's state, as reported in ``infos[agent]["state"]``."""

    DR_NotLost = 0
    DR_Lost = 1
    PL_dagger = 2
    PL = 3


OBS_FIELDS = (
    "gamma",
    "lost",
    "mode_DR",
    "mode_PL_dagger",
    "mode_PL",
    "pl_dagger_progress",
    "rate_all",
    "rate_effective",
    "time_fraction",
)
"""Order of the per-robot observation vector."""

OBS_DIM = len(OBS_FIELDS)
TYPE_FIELDS = ("r_L_factor", "tau_p_factor")
"""Columns a heterogeneous config (``SwarmConfig.r_L_factor`` or ``tau_p_factor``) adds
after ``OBS_FIELDS``: the robot's own factors."""
EXTRA_FIELDS = ("rate_corrective", "rate_all_memory")
"""Columns beyond the paper's, after the others, each where its config option asks for it
(``SwarmConfig.observe_corrective``, ``tau_memory``): a DR's windowed rate of meetings
with a PL, and the rate of all interactions under an exponential memory, both 1/s."""


@dataclass
class Constants:
    """Per-robot constants of a config, as tensors on the simulation's device."""

    dp0: torch.Tensor  # (N,) metres
    err_thresh: torch.Tensor  # (N,) |dp| at gamma_thresh, metres


@dataclass
class SwarmState:
    """The state of B swarms; every tensor has the batch as its first dimension."""

    t: torch.Tensor  # (B,) int64 steps elapsed
    mode: torch.Tensor  # (B, N) int64 DR / PL_DAGGER / PL
    err: torch.Tensor  # (B, N) float32 |delta p|, metres (frozen in PL_dagger, 0 for PL)
    # Step counts are float32 (exact below 2**24 steps, which the config enforces) because
    # they feed float arithmetic every step, and conversions dominate at small B.
    age: torch.Tensor  # (B, N) steps since the last correction (meaningful for DRs)
    # the error the last fix left (cfg.fix_noise; zero after a perfect fix or a switch to DR)
    residual: torch.Tensor  # (B, N) float32 metres
    # estimated disorientation (cfg.estimate_bias, cfg.estimate_noise): each robot's drift
    # factor m, drawn at reset (ones otherwise), and this step's measurement noise, metres
    drift_factor: torch.Tensor  # (B, N) float32
    estimate_noise: torch.Tensor  # (B, N) float32
    failed: torch.Tensor  # (B, N) bool robots that failed for good (cfg.failure_rate, failures)
    pd_elapsed: torch.Tensor  # (B, N) steps spent in the current PL_dagger (0 outside)
    pd_needed: torch.Tensor  # (B, N) steps the current PL_dagger lasts
    # (all, effective, and with observe_corrective a DR's meetings with a PL)
    window: torch.Tensor  # (B, W, C, N) int8/int16 ring of per-step counts, C = 2 or 3
    window_sum: torch.Tensor  # (B, C, N) int32 counts within the window
    # tau_memory only ((B, 0) otherwise): the exponential average of the robot's all-
    # interactions rate, 1/s, before the weighting by the time since reset
    rate_memory: torch.Tensor  # (B, N) float32
    productive: torch.Tensor  # (B, N) int32 steps spent DR_NotLost so far
    # each swarm's swarm-wide interaction rate, 1/s: the config's r_int, the simulator's
    # per-swarm rates, or a draw from cfg.r_int_range at every reset (well-mixed only);
    # under cfg.r_int_schedule, the schedule's first rate (the models read the schedule)
    r_int: torch.Tensor  # (B,) float64
    # spatial model only (zeros otherwise): where this run puts each robot's trajectory
    placement: torch.Tensor  # (B, N, 2) float32 angle about the axis (rad), shift along it (m)
    # the line of sight this placement gives every pair at every step, (B, steps + 1, pairs)
    # bool; (B, 0, 0) when not spatial or too large to hold (then computed every step)
    sight: torch.Tensor

    @property
    def batch_size(self) -> int:
        return self.t.shape[0]

    @property
    def sum_all(self) -> torch.Tensor:
        """(B, N) interactions within the window."""
        return self.window_sum[:, 0]

    @property
    def sum_eff(self) -> torch.Tensor:
        """(B, N) effective interactions within the window."""
        return self.window_sum[:, 1]

    def clone(self) -> SwarmState:
        return SwarmState(**{f.name: getattr(self, f.name).clone() for f in fields(self)})

    def select(self, index) -> SwarmState:
        """The swarms at ``index`` (a slice or an index tensor), as a new state."""
        return SwarmState(**{f.name: getattr(self, f.name)[index].clone() for f in fields(self)})

    def assign(self, index, other: SwarmState) -> None:
        """Write ``other`` (one swarm per entry of ``index``) into the swarms at ``index``."""
        for f in fields(self):
            getattr(self, f.name)[index] = getattr(other, f.name)


@dataclass
class Draws:
    """The randomness of one step for B swarms (see :meth:`Simulator.draw`)."""

    loss: torch.Tensor | None  # loss model's draw, (B, N) or None
    pd_steps: torch.Tensor  # (B, N) float32 PL_dagger length in steps, for robots that switch now
    ev_a: torch.Tensor  # (B, M) int64 first robot of each event
    ev_b: torch.Tensor  # (B, M) int64 second robot
    ev_valid: torch.Tensor  # (B, M) bool the event happens
    fix: torch.Tensor | None = None  # (B, N) float32 residual of a fix now (cfg.fix_noise > 0)
    estimate: torch.Tensor | None = None  # (B, N) float32 measurement noise (cfg.estimate_noise > 0)
    fail: torch.Tensor | None = None  # (B, N) float32 uniform draws of failures (cfg.failure_rate > 0)

    def select(self, index) -> Draws:
        """The draws of the swarms at ``index``, as if drawn for them alone."""
        return Draws(
            **{
                f.name: None if getattr(self, f.name) is None else getattr(self, f.name)[index]
                for f in fields(self)
            }
        )


@dataclass
class StepResult:
    reward: torch.Tensor  # (B, N) float64
    truncated: torch.Tensor  # (B,) bool
    code: torch.Tensor  # (B, N) int64 AgentState codes of the new state
