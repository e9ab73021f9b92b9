"""The batched simulation core: B swarms x N robots, in torch, batch-first, any device.

Everything the PettingZoo and TorchRL adapters expose is computed here, once per step, for
the whole batch. Randomness comes only from the ``torch.Generator`` passed in, and is drawn
up front by :func:`draw` so that :func:`apply` is a deterministic function of the state,
the actions and the draws.

One step, from t to t + dt, in this order (the order is part of the model):

1. Switch actions act at t: a DR (lost or not) that switches enters PL_dagger with its error
   frozen; a PL that switches becomes a DR with zero error; PL_dagger ignores its action.
2. Dead reckoners' errors grow to t + dt (the loss model).
3. The step's interaction events happen, with the modes of step 1 and the lost flags of
   step 2: a PL corrects the DR it meets (only a lost one under basic collaboration). A
   PL_dagger corrects no one. Every event counts for both robots in the "all" window;
   a DR meeting a PL or PL_dagger counts for both in the "effective" window.
4. PL_dagger robots whose time is up become PL (error zero).
5. The productivity of the step is that of the state at t + dt.

State codes (exported as :class:`AgentState`): 0 DR_NotLost, 1 DR_Lost, 2 PL_dagger, 3 PL.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum

import torch

from .config import SwarmConfig
from .models import INTERACTION_MODELS, LOSS_MODELS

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
    age: torch.Tensor  # (B, N) int64 steps as a DR since the last correction
    pd_elapsed: torch.Tensor  # (B, N) int64 steps spent in the current PL_dagger
    pd_needed: torch.Tensor  # (B, N) int64 steps the current PL_dagger lasts
    win_all: torch.Tensor  # (B, W, N) int16 ring of per-step interaction counts
    win_eff: torch.Tensor  # (B, W, N) int16 ring of per-step effective counts
    sum_all: torch.Tensor  # (B, N) int32 interactions within the window
    sum_eff: torch.Tensor  # (B, N) int32 effective interactions within the window
    productive: torch.Tensor  # (B, N) int64 steps spent DR_NotLost so far

    @property
    def batch_size(self) -> int:
        return self.t.shape[0]

    def clone(self) -> SwarmState:
        return SwarmState(**{f.name: getattr(self, f.name).clone() for f in fields(self)})

    def select(self, index) -> SwarmState:
        """The swarms at ``index`` (a slice or an index tensor), as a new state."""
        return SwarmState(**{f.name: getattr(self, f.name)[index].clone() for f in fields(self)})


@dataclass
class Draws:
    """The randomness of one step for B swarms (see :func:`draw`)."""

    loss: torch.Tensor | None  # loss model's draw, (B, N) or None
    pd_steps: torch.Tensor  # (B, N) int64 PL_dagger length for robots that switch now
    ev_a: torch.Tensor  # (B, M) int64 first robot of each event
    ev_b: torch.Tensor  # (B, M) int64 second robot
    ev_valid: torch.Tensor  # (B, M) bool the event happens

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
    reward: torch.Tensor  # (B, N) float32
    truncated: torch.Tensor  # (B,) bool


class Simulator:
    """The batched core for one config on one device.

    ``Simulator(cfg, device)`` holds only constants; all evolving quantities live in the
    :class:`SwarmState` it creates and steps (in place).
    """

    def __init__(self, cfg: SwarmConfig, device: torch.device | str = "cpu") -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        dp0 = torch.tensor(cfg.dp0_per_agent, dtype=torch.float32, device=self.device)
        thr = torch.tensor(cfg.err_thresh, dtype=torch.float32, device=self.device)
        self.const = Constants(dp0=dp0, err_thresh=thr)
        self.loss_model = LOSS_MODELS[cfg.loss](cfg, self.const)
        self.interaction_model = INTERACTION_MODELS[cfg.interactions](cfg, self.const)
        self._initial_mode = torch.full((cfg.N,), DR, dtype=torch.int64, device=self.device)
        self._initial_mode[list(cfg.initial_pl_indices)] = PL
        self._W = cfg.window_steps
        self._window_s = self._W * cfg.dt
        self._n_steps = cfg.n_steps
        self._dt_over_T = 1.0 / cfg.n_steps
        self._team = cfg.reward == "team"
        self._smart = cfg.collaboration == "smart"
        self._exponential_pd = cfg.pl_dagger == "exponential"

    # --- creating and resetting -----------------------------------------------------------
    def init(self, B: int) -> SwarmState:
        """A fresh state for B swarms at t = 0: the initial PLs of the config, the others DR
        with zero error, empty interaction windows."""
        if not isinstance(B, int) or B < 1:
            raise ValueError(f"B={B!r} out of range: must be an int >= 1")
        N, W, dev = self.cfg.N, self._W, self.device
        zeros_i = torch.zeros((B, N), dtype=torch.int64, device=dev)
        return SwarmState(
            t=torch.zeros(B, dtype=torch.int64, device=dev),
            mode=self._initial_mode.expand(B, N).clone(),
            err=torch.zeros((B, N), dtype=torch.float32, device=dev),
            age=zeros_i.clone(),
            pd_elapsed=zeros_i.clone(),
            pd_needed=zeros_i.clone(),
            win_all=torch.zeros((B, W, N), dtype=torch.int16, device=dev),
            win_eff=torch.zeros((B, W, N), dtype=torch.int16, device=dev),
            sum_all=torch.zeros((B, N), dtype=torch.int32, device=dev),
            sum_eff=torch.zeros((B, N), dtype=torch.int32, device=dev),
            productive=zeros_i.clone(),
        )

    def reset(
        self, state: SwarmState, mask: torch.Tensor, initial_pl: torch.Tensor | None = None
    ) -> None:
        """Reset, in place, the swarms where ``mask`` (B bool) is set; the others go on.

        ``initial_pl`` (B x N bool), if given, replaces the config's initial PLs for the
        swarms being reset (one initial mode configuration per swarm).
        """
        B, N = state.batch_size, self.cfg.N
        mask = torch.as_tensor(mask, dtype=torch.bool, device=self.device)
        if mask.shape != (B,):
            raise ValueError(f"mask has shape {tuple(mask.shape)}: must be ({B},)")
        fresh = self.init(B)
        if initial_pl is not None:
            initial_pl = torch.as_tensor(initial_pl, dtype=torch.bool, device=self.device)
            if initial_pl.shape != (B, N):
                raise ValueError(
                    f"initial_pl has shape {tuple(initial_pl.shape)}: must be ({B}, {N})"
                )
            fresh.mode = torch.where(initial_pl, PL, DR)
        for f in fields(state):
            old, new = getattr(state, f.name), getattr(fresh, f.name)
            m = mask.view((B,) + (1,) * (old.dim() - 1))
            setattr(state, f.name, torch.where(m, new, old))

    # --- one step -------------------------------------------------------------------------
    def draw(self, state: SwarmState, generator: torch.Generator) -> Draws:
        """All the randomness of the next step, for every swarm of ``state``."""
        B, N = state.batch_size, self.cfg.N
        loss = self.loss_model.draw(B, generator)
        if self._exponential_pd:
            seconds = torch.empty((B, N), device=self.device).exponential_(
                1.0 / self.cfg.tau_p, generator=generator
            )
            pd_steps = torch.ceil(seconds / self.cfg.dt).to(torch.int64).clamp_(min=1)
        else:
            pd_steps = torch.full(
                (B, N), self.cfg.tau_p_steps, dtype=torch.int64, device=self.device
            )
        a, b, valid = self.interaction_model.draw(state, generator)
        return Draws(loss=loss, pd_steps=pd_steps, ev_a=a, ev_b=b, ev_valid=valid)

    def step(
        self, state: SwarmState, switch: torch.Tensor, generator: torch.Generator
    ) -> StepResult:
        """Draw and apply one step; ``switch`` is B x N (bool or 0/1)."""
        return self.apply(state, switch, self.draw(state, generator))

    def apply(self, state: SwarmState, switch: torch.Tensor, draws: Draws) -> StepResult:
        """Advance every swarm of ``state`` by one step, in place (see the module doc)."""
        s = state
        switch = switch.to(torch.bool)

        # 1. switching
        to_pd = switch & (s.mode == DR)
        to_dr = switch & (s.mode == PL)
        s.mode = torch.where(to_pd, PL_DAGGER, torch.where(to_dr, DR, s.mode))
        s.pd_elapsed = torch.where(to_pd, 0, s.pd_elapsed)
        s.pd_needed = torch.where(to_pd, draws.pd_steps, s.pd_needed)
        s.err = torch.where(to_dr, 0.0, s.err)
        s.age = torch.where(to_dr, 0, s.age)

        # 2. error growth of dead reckoners
        dr = s.mode == DR
        self.loss_model.advance(s, dr, draws.loss)
        lost = dr & (s.err > self.const.err_thresh)

        # 3. interactions
        new_all, new_eff = self._interact(s, dr, lost, draws)

        # 4. PL_dagger -> PL
        pd = s.mode == PL_DAGGER
        s.pd_elapsed += pd
        done = pd & (s.pd_elapsed >= s.pd_needed)
        s.mode = torch.where(done, PL, s.mode)
        s.err = torch.where(done, 0.0, s.err)

        # windows: replace the oldest step's counts by this step's
        slot = (torch.arange(s.batch_size, device=self.device), s.t % self._W)
        s.sum_all += new_all - s.win_all[slot]
        s.sum_eff += new_eff - s.win_eff[slot]
        s.win_all[slot] = new_all.to(torch.int16)
        s.win_eff[slot] = new_eff.to(torch.int16)
        s.t += 1

        # 5. productivity of the new state
        productive = (s.mode == DR) & (s.err <= self.const.err_thresh)
        s.productive += productive
        if self._team:
            frac = productive.sum(dim=1, keepdim=True, dtype=torch.float32) / self.cfg.N
            reward = (frac * self._dt_over_T).expand(-1, self.cfg.N)
        else:
            reward = productive.to(torch.float32) * self._dt_over_T
        return StepResult(reward=reward, truncated=s.t >= self._n_steps)

    def _interact(self, s, dr, lost, draws):
        B, N = s.batch_size, self.cfg.N
        a, b, valid = draws.ev_a, draws.ev_b, draws.ev_valid
        if a.shape[1] == 0:
            zero = torch.zeros((B, N), dtype=torch.int32, device=self.device)
            return zero, zero
        mode_a, mode_b = s.mode.gather(1, a), s.mode.gather(1, b)
        dr_a, dr_b = mode_a == DR, mode_b == DR
        eligible = dr if self._smart else lost
        fix_a = valid & (mode_b == PL) & eligible.gather(1, a)
        fix_b = valid & (mode_a == PL) & eligible.gather(1, b)
        effective = valid & ((dr_a & (mode_b != DR)) | (dr_b & (mode_a != DR)))

        ends = torch.cat([a, b], dim=1)
        fixed = torch.zeros((B, N), dtype=torch.int32, device=self.device)
        fixed.scatter_add_(1, ends, torch.cat([fix_a, fix_b], dim=1).to(torch.int32))
        new_all = torch.zeros((B, N), dtype=torch.int32, device=self.device)
        new_all.scatter_add_(1, ends, torch.cat([valid, valid], dim=1).to(torch.int32))
        new_eff = torch.zeros((B, N), dtype=torch.int32, device=self.device)
        new_eff.scatter_add_(1, ends, torch.cat([effective, effective], dim=1).to(torch.int32))

        corrected = fixed > 0
        s.err = torch.where(corrected, 0.0, s.err)
        s.age = torch.where(corrected, 0, s.age)
        return new_all, new_eff

    # --- what the robots see ----------------------------------------------------------------
    def agent_state(self, state: SwarmState) -> torch.Tensor:
        """B x N int64 :class:`AgentState` codes."""
        lost = (state.mode == DR) & (state.err > self.const.err_thresh)
        return torch.where(state.mode == DR, lost.to(torch.int64), state.mode + 1)

    def gamma(self, state: SwarmState) -> torch.Tensor:
        """B x N disorientation gamma = 1 - exp(-|dp| / dp0)."""
        return -torch.expm1(-state.err / self.const.dp0)

    def rates(self, state: SwarmState) -> tuple[torch.Tensor, torch.Tensor]:
        """Windowed interaction rates (all, effective), 1/s: the count in the last window
        divided by the time the window covers so far (zero at t = 0)."""
        elapsed = torch.clamp(state.t, max=self._W).to(torch.float32) * self.cfg.dt
        denom = torch.clamp(elapsed, min=self.cfg.dt).unsqueeze(1)
        return state.sum_all / denom, state.sum_eff / denom

    def observe(self, state: SwarmState) -> torch.Tensor:
        """B x N x OBS_DIM float32 observations, in the order of :data:`OBS_FIELDS`."""
        code = self.agent_state(state)
        mode_1hot = torch.nn.functional.one_hot(state.mode, 3).to(torch.float32)
        progress = torch.where(
            state.mode == PL_DAGGER,
            torch.clamp(state.pd_elapsed * (self.cfg.dt / self.cfg.tau_p), max=1.0),
            0.0,
        )
        rate_all, rate_eff = self.rates(state)
        time_frac = (state.t.to(torch.float32) / self._n_steps).unsqueeze(1).expand_as(rate_all)
        parts = (
            self.gamma(state).unsqueeze(2),
            (code == AgentState.DR_Lost).to(torch.float32).unsqueeze(2),
            mode_1hot,
            progress.to(torch.float32).unsqueeze(2),
            rate_all.unsqueeze(2),
            rate_eff.unsqueeze(2),
            time_frac.unsqueeze(2),
        )
        return torch.cat(parts, dim=2)

    def action_mask(self, state: SwarmState) -> torch.Tensor:
        """B x N x 2 int8: keep is always allowed, switch is not during PL_dagger."""
        can_switch = (state.mode != PL_DAGGER).to(torch.int8)
        return torch.stack([torch.ones_like(can_switch), can_switch], dim=2)

    def productivity(self, state: SwarmState) -> torch.Tensor:
        """B x N productivity so far: steps spent DR_NotLost over the episode's steps.

        At truncation its mean over robots is the episode's <Pi/N>, the team return."""
        return state.productive.to(torch.float64) / self._n_steps

    def global_state(self, state: SwarmState, obs: torch.Tensor | None = None) -> torch.Tensor:
        """B x (N * OBS_DIM + 4) float32: every robot's observation, then the fraction of
        the swarm in each AgentState (for centralized critics)."""
        if obs is None:
            obs = self.observe(state)
        code = self.agent_state(state)
        counts = torch.nn.functional.one_hot(code, 4).sum(dim=1).to(torch.float32)
        return torch.cat([obs.flatten(1), counts / self.cfg.N], dim=1)

