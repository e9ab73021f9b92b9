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

from . import geometry

if TYPE_CHECKING:
    from .config import SwarmConfig
    from .state import Constants, SwarmState


class LossModel(Protocol):
    """Error growth of dead reckoners between corrections."""

    def draw(self, B: int, generator: torch.Generator) -> torch.Tensor | None:
        """The randomness of one step for B swarms (None when there is none)."""

    def advance(self, state: SwarmState, dr: torch.Tensor, draw: torch.Tensor | None) -> None:
        """Grow, in place, the error of the robots in ``dr`` (B x N bool) by one step."""

    def start(self, lost: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Errors and ages (B x N each) of a random initial state: robots in ``lost`` are
        lost, the others not; ``u`` is a uniform draw per robot to place them."""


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
        if cfg.r_L_factor is not None:  # heterogeneous robots: one tau_L each, (N,)
            self._L = torch.tensor(cfg.tau_L_steps_per_agent, dtype=torch.float32,
                                   device=const.err_thresh.device)
        self._thresh = const.err_thresh
        self._max_ratio = self.MAX_ERR_OVER_DP0 / -math.log1p(-cfg.gamma_thresh)
        self._noisy = cfg.fix_noise > 0
        self._max_err = const.dp0 * self.MAX_ERR_OVER_DP0

    def draw(self, B: int, generator: torch.Generator) -> None:
        return None

    def start(self, lost, u):
        # not lost: a uniform point of [0, tau_L); lost: past it, up to 2 tau_L (strictly
        # past, since at exactly tau_L a DR is not yet lost)
        age = torch.where(lost, (2.0 - u) * self._L, u * self._L)
        ratio = torch.div(age, self._L).clamp_(max=self._max_ratio)
        return ratio * self._thresh, age

    def advance(self, state: SwarmState, dr: torch.Tensor, draw: None) -> None:
        # every clock ticks; a correction or a switch back to DR restarts it, so it is
        # the time since the last correction for every DR, and only DRs read it
        state.age += 1.0
        # err = err_thresh * (age / tau_L_steps): the true division gives exactly 1 at
        # age == tau_L_steps, so err == err_thresh there, which is not lost (the test is
        # strict) and the crossing falls exactly tau_L after the correction
        ratio = torch.div(state.age, self._L).clamp_(max=self._max_ratio)
        if self._noisy:
            # a noisy fix's residual, plus the same growth: lost tau_L (1 - residual /
            # err_thresh) after the fix (at once if the residual is past the threshold)
            grown = torch.minimum(ratio * self._thresh + state.residual, self._max_err)
            state.err = torch.where(dr, grown, state.err)
            return
        state.err = torch.where(dr, ratio * self._thresh, state.err)


class PoissonLoss:
    """Mean-field loss: a not-lost DR gets lost at rate r_L (memoryless). The error then
    jumps to twice the threshold error, gamma = 1 - (1 - gamma_thresh)^2, and stays there
    until a correction: only the lost flag matters to the dynamics. A noisy fix's residual
    is the error until then; one past the threshold leaves the robot lost."""

    def __init__(self, cfg: SwarmConfig, const: Constants) -> None:
        self._p = -math.expm1(-cfg.r_L * cfg.dt)
        if cfg.r_L_factor is not None:  # heterogeneous robots: one chance each, (N,)
            rates = torch.tensor(cfg.r_L_per_agent, dtype=torch.float64)
            self._p = (-torch.expm1(-rates * cfg.dt)).to(torch.float32).to(const.err_thresh.device)
        self._thresh = const.err_thresh
        self._jump = 2.0 * const.err_thresh
        self._N = cfg.N
        self._device = const.err_thresh.device

    def draw(self, B: int, generator: torch.Generator) -> torch.Tensor:
        return torch.rand((B, self._N), generator=generator, device=self._device)

    def start(self, lost, u):
        # memoryless: a not-lost DR has no age that matters, a lost one the jumped error
        zeros = torch.zeros_like(u)
        return torch.where(lost, self._jump, zeros), zeros

    def advance(self, state: SwarmState, dr: torch.Tensor, draw: torch.Tensor) -> None:
        state.age += 1.0
        newly_lost = dr & (draw < self._p) & (state.err <= self._thresh)
        state.err = torch.where(newly_lost, self._jump, state.err)


class _WellMixed:
    """Events join uniformly random pairs of distinct robots, several per step allowed.

    With ``per_swarm``, each swarm's rate is its own (``SwarmState.r_int``: a sweep over
    r_int run as one batch, or rates drawn at reset) instead of the config's single rate."""

    def __init__(self, cfg: SwarmConfig, const: Constants, per_swarm: bool) -> None:
        self._N = cfg.N
        self._device = const.err_thresh.device
        self._dt = cfg.dt
        self._per_swarm = per_swarm
        self._per_step = cfg.r_int * cfg.dt
        self._none: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}
        # one draw on [0, N (N - 1)) picks an ordered pair of distinct robots: pair p is
        # (a, b) with a = p // (N - 1) and b the (p % (N - 1))-th robot other than a, the
        # row-major order of the N x N table without its diagonal (which is never built:
        # it would take N^2 memory)
        self._n_pairs = cfg.N * (cfg.N - 1)
        # r_int_schedule: each piece's start and length in steps and its events per step
        self._schedule = None
        if cfg.r_int_schedule is not None:
            starts = [start / cfg.dt for start, _ in cfg.r_int_schedule]
            lengths = [b - a for a, b in zip(starts, starts[1:])] + [math.inf]
            self._schedule = tuple(
                torch.tensor(v, dtype=torch.float64, device=self._device)
                for v in (starts, lengths, [rate * cfg.dt for _, rate in cfg.r_int_schedule])
            )

    def _expected(self, t: torch.Tensor) -> torch.Tensor:
        """Expected events of a scheduled swarm from time 0 to step ``t`` (float64)."""
        starts, lengths, per_step = self._schedule
        elapsed = (t.to(torch.float64).unsqueeze(-1) - starts).clamp_(min=0.0)
        return (elapsed.minimum(lengths) * per_step).sum(dim=-1)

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
        pair.index_copy_(0, slot, torch.randint(self._n_pairs, slot.shape,
                                                generator=generator, device=self._device))
        a = torch.div(pair, self._N - 1, rounding_mode="floor")
        b = pair - a * (self._N - 1)
        b += b >= a
        return a.view(B, M), b.view(B, M), valid


class PeriodicInteractions(_WellMixed):
    """One event every tau_int exactly (the paper's simulation), the first at t = tau_int.
    The step from t to t + dt holds the events whose times fall in (t, t + dt]."""

    TABLE_STEPS = 1_000_000

    def __init__(self, cfg: SwarmConfig, const: Constants, per_swarm: bool) -> None:
        super().__init__(cfg, const, per_swarm)
        # with one rate, the event counts of every step of an episode are looked up instead
        # of recomputed; very long episodes use the formula rather than hold such a table
        self._table = None
        if not per_swarm:
            steps = min(cfg.n_steps, self.TABLE_STEPS)
            self._table = self._steps(torch.arange(steps, device=self._device))

    @staticmethod
    def _formula(t: torch.Tensor, per_step: float | torch.Tensor) -> torch.Tensor:
        # float64 and a small tolerance so that an event time on a step end counts once
        t = t.to(torch.float64)
        upto = torch.floor((t + 1) * per_step + 1e-9)
        before = torch.floor(t * per_step + 1e-9)
        return (upto - before).to(torch.int64)

    def _steps(self, t: torch.Tensor) -> torch.Tensor:
        """Events of the steps ``t`` at the config's rate or schedule."""
        if self._schedule is None:
            return self._formula(t, self._per_step)
        # an event wherever the expected count since 0 reaches a whole number
        upto = torch.floor(self._expected(t + 1) + 1e-9)
        return (upto - torch.floor(self._expected(t) + 1e-9)).to(torch.int64)

    def _counts(self, state, generator):
        if self._per_swarm:
            return self._formula(state.t, state.r_int * self._dt)
        table = self._table
        if table is not None and bool((state.t < table.shape[0]).all()):
            return table[state.t]
        return self._steps(state.t)


class PoissonInteractions(_WellMixed):
    """Events at swarm-wide rate r_int, a Poisson number per step."""

    def _counts(self, state, generator):
        B = state.t.shape[0]
        if self._per_swarm:
            lam = (state.r_int * self._dt).to(torch.float32)
        elif self._schedule is not None:
            # the expected events of the step, exact where a change falls inside it
            lam = (self._expected(state.t + 1) - self._expected(state.t)).to(torch.float32)
        else:
            lam = torch.full((B,), self._per_step, dtype=torch.float32, device=self._device)
        return torch.poisson(lam, generator=generator).to(torch.int64)


class DriftLoss:
    """Paper section 6: the error replays a trajectory dataset. A DR last corrected at step
    c has, at step t, the difference between its dead-reckoned and its true displacement
    since c: ``|offset[t] - offset[c]|`` with offset = dead_reckoned - truth. A correction
    resets it to zero, and it grows again from the dataset. Rotating or shifting a
    trajectory (the runs' placements) leaves it unchanged."""

    def __init__(self, cfg: SwarmConfig, const: Constants) -> None:
        data = cfg.trajectory_data
        device = const.err_thresh.device
        offset = torch.as_tensor(data.offset[:, : cfg.n_steps + 1], dtype=torch.float64)
        self._samples = offset.shape[1]
        self._offset = offset.reshape(-1, 3).to(torch.float32).to(device)
        self._row = (torch.arange(cfg.N, device=device) * self._samples).view(1, -1)
        self._noisy = cfg.fix_noise > 0

    def draw(self, B: int, generator: torch.Generator) -> None:
        return None

    def start(self, lost, u):
        # a replayed trajectory has no drift before t = 0: every DR starts at zero error
        zeros = torch.zeros_like(u)
        return zeros, zeros.clone()

    def advance(self, state: SwarmState, dr: torch.Tensor, draw: None) -> None:
        # age counts the steps since the last correction (or switch back to DR), so the
        # reference sample is (t + 1) - age
        state.age += 1.0
        # past T (only if a caller steps on) the last sample is held
        now = (state.t + 1).clamp(max=self._samples - 1).view(-1, 1)
        ref = (now - state.age.to(torch.int64)).clamp_(min=0)
        delta = self._offset[self._row + now] - self._offset[self._row + ref]
        err = torch.linalg.vector_norm(delta, dim=-1)
        if self._noisy:
            # the residual of a noisy fix adds to the drift since it (the worst case of
            # |residual + drift|: their directions are not modelled)
            err = err + state.residual
        state.err = torch.where(dr, err, state.err)


class SpatialInteractions:
    """Paper section 6: robots meet only while in line of sight on the cylinder.

    Every unordered pair in line of sight (:func:`sacrifice_env.geometry.line_of_sight`, at
    the positions of the step's end) interacts with probability ``1 - exp(-detection_rate
    * dt)`` per step, except during the ``comm_off`` windows. One uniform is drawn per pair
    every step, seen or not, so the generator advances the same way whatever the robots do.

    Positions come from the dataset's true trajectories moved by each run's placement
    (``SwarmState.placement``: an angle about the axis and a shift along it per robot)."""

    TABLE_LIMIT = 2**26  # entries (bytes) of the line-of-sight table of one batch
    TABLE_CHUNK = 2**16  # robot-steps of geometry per chunk while building it

    def __init__(self, cfg: SwarmConfig, const: Constants, per_swarm: bool) -> None:
        if per_swarm:
            raise ValueError("per-swarm r_int does not apply to spatial interactions")
        self._arange: dict[int, torch.Tensor] = {}
        data = cfg.trajectory_data
        device = const.err_thresh.device
        self._device = device
        n = cfg.n_steps + 1
        theta, z = data.cylindrical()
        self._theta = torch.as_tensor(theta[:, :n], dtype=torch.float32).T.contiguous().to(device)
        self._z = torch.as_tensor(z[:, :n], dtype=torch.float32).T.contiguous().to(device)
        self.radius, self.height = float(data.radius), float(data.height)
        self._cfg = cfg
        self._N = cfg.N
        self._random = cfg.placement == "random"
        # the z shift that keeps each robot's replayed trajectory on the cylinder
        self._shift_low = torch.as_tensor(-z[:, :n].min(axis=1), dtype=torch.float32).to(device)
        self._shift_high = torch.as_tensor(
            self.height - z[:, :n].max(axis=1), dtype=torch.float32
        ).to(device).clamp(min=self._shift_low)
        self._p = -math.expm1(-cfg.detection_rate * cfg.dt)
        steps = torch.arange(n, dtype=torch.float64) * cfg.dt
        on = torch.ones(n, dtype=torch.bool)
        for start, end in cfg.comm_off:
            on &= ~((steps >= start - 1e-9) & (steps < end - 1e-9))
        self._comm_on = on.to(device)
        a, b = torch.triu_indices(cfg.N, cfg.N, offset=1)
        self._pair_a, self._pair_b = a.to(device), b.to(device)

    def _swarms(self, B: int) -> torch.Tensor:
        rows = self._arange.get(B)
        if rows is None:
            rows = self._arange[B] = torch.arange(B, device=self._device)
        return rows

    def place(self, B: int, generator: torch.Generator | None) -> torch.Tensor:
        """(B, N, 2) placements (angle in radians, z shift in metres) for B new runs."""
        out = torch.zeros((B, self._N, 2), dtype=torch.float32, device=self._device)
        if not self._random:
            return out
        if generator is None:
            raise ValueError("placement='random' draws each run's placement: pass a generator")
        u = torch.rand((B, self._N, 2), generator=generator, device=self._device)
        out[..., 0] = u[..., 0] * (2 * math.pi)
        out[..., 1] = self._shift_low + u[..., 1] * (self._shift_high - self._shift_low)
        return out

    def table(self, placement: torch.Tensor) -> torch.Tensor:
        """(B, steps + 1, pairs) bool line of sight of every pair at every step of the
        episode, for swarms with these placements; (B, 0, 0) when it would take more than
        ``TABLE_LIMIT`` entries, and :meth:`draw` then works it out step by step.

        Computed in chunks of steps, it turns a step's geometry (some fifty small tensor
        operations) into one lookup: most of the step's time at small B."""
        B, S, P = placement.shape[0], self._theta.shape[0], self._pair_a.shape[0]
        if B * S * P > self.TABLE_LIMIT:
            return torch.zeros((B, 0, 0), dtype=torch.bool, device=self._device)
        out = torch.empty((B, S, P), dtype=torch.bool, device=self._device)
        chunk = max(1, self.TABLE_CHUNK // (B * self._N))
        c = self._cfg
        for start in range(0, S, chunk):
            stop = min(S, start + chunk)
            theta = self._theta[start:stop].unsqueeze(0) + placement[:, None, :, 0]
            z = self._z[start:stop].unsqueeze(0) + placement[:, None, :, 1]
            pos = geometry.sensor_positions(theta, z, self.radius, c.sensor_height)
            vis = geometry.line_of_sight(pos.flatten(0, 1), self.radius, c.sensing_range, c.body_radius)
            out[:, start:stop] = vis[:, self._pair_a, self._pair_b].view(B, stop - start, P)
        return out

    def positions(self, state: SwarmState, step: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, 3) sensor positions at ``step`` (B,), by default the state's time."""
        t = (state.t if step is None else step).clamp(max=self._theta.shape[0] - 1)
        theta = self._theta[t] + state.placement[..., 0]
        z = self._z[t] + state.placement[..., 1]
        return geometry.sensor_positions(theta, z, self.radius, self._cfg.sensor_height)

    def visible(self, state: SwarmState, step: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, N) bool line of sight at ``step`` (B,), by default the state's time."""
        c = self._cfg
        pos = self.positions(state, step)
        return geometry.line_of_sight(pos, self.radius, c.sensing_range, c.body_radius)

    def draw(self, state, generator):
        step = (state.t + 1).clamp(max=self._comm_on.shape[0] - 1)
        if state.sight.shape[1] > 0:
            seen = state.sight[self._swarms(state.batch_size), step]
        else:
            seen = self.visible(state, step)[:, self._pair_a, self._pair_b]
        u = torch.rand(seen.shape, generator=generator, device=self._device)
        valid = seen & (u < self._p) & self._comm_on[step].unsqueeze(1)
        B = seen.shape[0]
        return self._pair_a.expand(B, -1), self._pair_b.expand(B, -1), valid


LOSS_MODELS: dict[str, type] = {
    "deterministic": DeterministicLoss,
    "poisson": PoissonLoss,
    "drift": DriftLoss,
}
INTERACTION_MODELS: dict[str, type] = {
    "periodic": PeriodicInteractions,
    "poisson": PoissonInteractions,
    "spatial": SpatialInteractions,
}
