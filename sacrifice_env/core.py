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
   step 2: a PL corrects the DR it meets (only a lost one under basic collaboration),
   to zero error or, with ``fix_noise``, to a drawn residual. A
   PL_dagger corrects no one. Every event counts for both robots in the "all" window;
   a DR meeting a PL or PL_dagger counts for both in the "effective" window; with
   ``observe_corrective``, a DR meeting a PL counts for the DR in a third window.
4. PL_dagger robots whose time is up become PL (error zero).
5. Robots fail (``failure_rate``, ``failures``): for good, from the end of this step.
6. The productivity of the step is that of the state at t + dt; a failed robot has none.

State codes (exported as :class:`AgentState`): 0 DR_NotLost, 1 DR_Lost, 2 PL_dagger, 3 PL.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from . import memory
from .config import SwarmConfig, steps_for
from .models import INTERACTION_MODELS, LOSS_MODELS
from .state import (
    DR,
    EXTRA_FIELDS,
    OBS_DIM,
    OBS_FIELDS,
    PL,
    PL_DAGGER,
    AgentState,
    Constants,
    Draws,
    StepResult,
    SwarmState,
    TYPE_FIELDS,
)

__all__ = ["OBS_DIM", "OBS_FIELDS", "AgentState", "Constants", "Draws", "Simulator",
           "StepResult", "SwarmState", "check_seed", "DR", "PL", "PL_DAGGER"]


SEED_MAX = 2**64 - 1  # the largest seed a torch.Generator takes


def check_seed(seed, name: str = "seed") -> int | None:
    """``seed`` as a plain int, or None; anything but None or a non-negative integer (a
    Python or numpy int, not a bool) up to 2**64 - 1 is refused, as Gymnasium refuses it."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"{name}={seed!r} ({type(seed).__name__}): must be None or an int "
                         f"in [0, 2**64 - 1]")
    seed = int(seed)
    if not 0 <= seed <= SEED_MAX:
        raise ValueError(f"{name}={seed} out of range: must be an int in [0, 2**64 - 1]")
    return seed


# the columns that hold rates (1/s), of the paper's and beyond
RATE_FIELDS = ("rate_all", "rate_effective") + EXTRA_FIELDS
# Rows indexed by AgentState code: the lost flag and the one-hot mode of the observation.
_CODE_FEATURES = torch.tensor(
    [[0, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=torch.float32
)
_CODE_ONE_HOT = torch.eye(4, dtype=torch.float32)


class Simulator:
    """The batched core for one config on one device.

    ``Simulator(cfg, device)`` holds only constants; all evolving quantities live in the
    :class:`SwarmState` it creates and steps (in place).

    On the CPU, parts of a step that have nothing to do (no switch, no event, nobody in
    PL_dagger) are skipped after a cheap check; on other devices every part runs, to avoid
    host synchronisation. Both paths compute the same thing.
    """

    def __init__(
        self,
        cfg: SwarmConfig,
        device: torch.device | str = "cpu",
        r_int: Sequence[float] | torch.Tensor | None = None,
    ) -> None:
        """``r_int``, if given, is one interaction rate per swarm (1/s), replacing
        ``cfg.r_int``; the simulator then only runs batches of exactly that many swarms."""
        if not isinstance(cfg, SwarmConfig):
            raise ValueError(f"Simulator takes a SwarmConfig (make_config(preset, ...)), got "
                             f"{type(cfg).__name__}")
        self.cfg = cfg
        self.device = torch.device(device)
        self.r_int = None
        if r_int is not None:
            for field in ("r_int_range", "r_int_schedule"):
                if getattr(cfg, field) is not None:
                    raise ValueError(f"give per-swarm r_int or a config with {field}, not both")
            rates = torch.as_tensor(r_int, dtype=torch.float64).flatten()
            for value in sorted(set(rates.tolist())):
                cfg.replace(r_int=value)  # validates each rate as the config would
            self.r_int = rates.to(self.device)
        per_swarm = self.r_int is not None or cfg.r_int_range is not None
        dp0 = torch.tensor(cfg.dp0_per_agent, dtype=torch.float32, device=self.device)
        thr = torch.tensor(cfg.err_thresh, dtype=torch.float32, device=self.device)
        self.const = Constants(dp0=dp0, err_thresh=thr)
        self.loss_model = LOSS_MODELS[cfg.loss](cfg, self.const)
        self.interaction_model = INTERACTION_MODELS[cfg.interactions](cfg, self.const, per_swarm)
        self._spatial = cfg.interactions == "spatial"
        self._initial_mode = torch.full((cfg.N,), DR, dtype=torch.int64, device=self.device)
        self._initial_mode[list(cfg.initial_pl_indices)] = PL
        self._W = cfg.window_steps
        self._C = cfg.window_rows
        # tau_memory: each step's all-interactions rate enters an exponential average
        # with weight _mem_a; observed, it is divided by the weight the steps so far hold
        self._mem_a = None if cfg.tau_memory is None else -math.expm1(-cfg.dt / cfg.tau_memory)
        self._gossip = cfg.memory_gossip
        self._n_steps = cfg.n_steps
        self._dt_over_T = 1.0 / cfg.n_steps
        self._team = cfg.reward == "team"
        self._smart = cfg.collaboration == "smart"
        self._exponential_pd = cfg.pl_dagger == "exponential"
        self._skip_idle = self.device.type == "cpu"
        # int8 window counters hold any step with at most 127 events; denser schedules use int16
        max_rate = cfg.max_r_int if self.r_int is None else float(self.r_int.max())
        self._max_rate = max_rate
        small = cfg.N <= 128 if self._spatial else max_rate * cfg.dt <= 20
        self._window_dtype = torch.int8 if small else torch.int16
        self._window_max = torch.iinfo(self._window_dtype).max
        self._neg_inv_dp0 = -1.0 / dp0
        self._progress_per_step = cfg.dt / cfg.tau_p
        # heterogeneous robots: each robot's PL_dagger progress and duration, and the
        # factors it observes
        self._tau_p = None
        self._types = None
        if cfg.tau_p_factor is not None:
            tau_p = torch.tensor(cfg.tau_p_per_agent, dtype=torch.float64)
            self._progress_per_step = (cfg.dt / tau_p).to(torch.float32).to(self.device)
            self._tau_p = tau_p.to(torch.float32).to(self.device)
        if cfg.heterogeneous:
            factors = [cfg.r_L_factor or (1.0,) * cfg.N, cfg.tau_p_factor or (1.0,) * cfg.N]
            self._types = torch.tensor(factors, dtype=torch.float32, device=self.device).T
        self._code_features = _CODE_FEATURES.to(self.device)
        self._code_one_hot = _CODE_ONE_HOT.to(self.device)
        self._random_start = cfg.initial_state == "random"
        self._fix_sigma = dp0 * cfg.fix_noise if cfg.fix_noise > 0 else None
        self._estimated = cfg.estimate_bias > 0 or cfg.estimate_noise > 0
        self._estimate_sigma = dp0 * cfg.estimate_noise if cfg.estimate_noise > 0 else None
        # failures: a chance per step, and the step at whose end each scheduled one falls
        self._fails = cfg.fails
        self._p_fail = -math.expm1(-cfg.failure_rate * cfg.dt) if cfg.failure_rate > 0 else None
        self._fail_step = None
        if cfg.failures:
            self._fail_step = torch.full((cfg.N,), -1, dtype=torch.int64, device=self.device)
            for seconds, robot in cfg.failures:
                self._fail_step[robot] = steps_for(seconds, cfg.dt)
        self._pd_fixed: dict[int, torch.Tensor] = {}
        self._slot_base: dict[int, torch.Tensor] = {}

    # --- creating and resetting -----------------------------------------------------------
    def init(
        self,
        B: int,
        generator: torch.Generator | None = None,
        initial_pl: torch.Tensor | None = None,
    ) -> SwarmState:
        """A fresh state for B swarms at t = 0.

        With ``initial_state="paper"`` (the default): the initial PLs of the config, the
        others DR with zero error, empty interaction windows. With ``"random"``, each swarm
        draws its PLs and its DRs' errors (see :class:`SwarmConfig`). ``initial_pl``
        (B x N bool), if given, replaces the initial PLs of either (one initial mode
        configuration per swarm). ``generator`` draws what is random: the placements of
        the trajectories (spatial interactions, ``placement="random"``), the rates of
        ``r_int_range`` and the random initial state; it is required when any applies.
        The draws come in that order."""
        if isinstance(B, (bool, np.bool_)) or not isinstance(B, (int, np.integer)) or B < 1:
            raise ValueError(f"B={B!r} out of range: must be an int >= 1")
        B = int(B)
        memory.check_batch(self.cfg, B)
        if self.r_int is not None and B != self.r_int.shape[0]:
            raise ValueError(f"B={B} must equal the {self.r_int.shape[0]} per-swarm r_int values")
        return self._fresh(B, generator, initial_pl, self.r_int)

    def _fresh(
        self,
        B: int,
        generator: torch.Generator | None,
        initial_pl: torch.Tensor | None,
        r_int: torch.Tensor | None,
    ) -> SwarmState:
        """:meth:`init` without its checks; ``r_int`` the (B,) fixed rates, if any."""
        N, W, dev = self.cfg.N, self._W, self.device
        if initial_pl is not None:
            initial_pl = torch.as_tensor(initial_pl, dtype=torch.bool, device=dev)
            if initial_pl.shape != (B, N):
                raise ValueError(
                    f"initial_pl has shape {tuple(initial_pl.shape)}: must be ({B}, {N})"
                )
        needs = (self.cfg.r_int_range is not None or self._random_start
                 or self.cfg.estimate_bias > 0)
        if needs and generator is None:
            raise ValueError("initial_state='random', r_int_range and estimate_bias draw at "
                             "every reset: pass a generator")
        zeros_f = torch.zeros((B, N), dtype=torch.float32, device=dev)
        if self._spatial:
            placement = self.interaction_model.place(B, generator)
            sight = self.interaction_model.table(placement)
        else:
            placement = torch.zeros((B, N, 2), dtype=torch.float32, device=dev)
            sight = torch.zeros((B, 0, 0), dtype=torch.bool, device=dev)
        if r_int is None:
            rate = self.cfg.r_int_pieces(0.0, self.cfg.dt)[0][0]  # under a schedule, at t = 0
            r_int = torch.full((B,), rate, dtype=torch.float64, device=dev)
            ranges = self.cfg.r_int_ranges
            if ranges:  # each swarm's range (a draw only for a mixture), then its rate in it
                bounds = torch.tensor([[math.log(v) for v in pair] for pair in ranges],
                                      dtype=torch.float64, device=dev)
                pick = torch.zeros(B, dtype=torch.long, device=dev)
                if len(ranges) > 1:
                    pick = torch.randint(len(ranges), (B,), generator=generator, device=dev)
                low, high = bounds[pick].unbind(-1)
                u = torch.rand(B, generator=generator, device=dev, dtype=torch.float64)
                r_int = torch.exp(low + (high - low) * u)
        err, age = zeros_f.clone(), zeros_f.clone()
        if self._random_start:
            mode, err, age = self._random_modes(B, generator)
        else:
            mode = self._initial_mode.expand(B, N).clone()
        if initial_pl is not None:
            mode = torch.where(initial_pl, PL, DR)
            err.masked_fill_(initial_pl, 0.0)
            age.masked_fill_(initial_pl, 0.0)
        drift_factor = torch.ones((B, N), dtype=torch.float32, device=dev)
        if self.cfg.estimate_bias > 0:  # drawn last, so the other draws are as before
            z = torch.randn((B, N), generator=generator, device=dev)
            drift_factor = z.mul_(self.cfg.estimate_bias).exp_()
        return SwarmState(
            t=torch.zeros(B, dtype=torch.int64, device=dev),
            mode=mode,
            err=err,
            age=age,
            residual=zeros_f.clone(),
            drift_factor=drift_factor,
            estimate_noise=zeros_f.clone(),
            failed=torch.zeros((B, N), dtype=torch.bool, device=dev),
            pd_elapsed=zeros_f.clone(),
            pd_needed=zeros_f.clone(),
            window=torch.zeros((B, W, self._C, N), dtype=self._window_dtype, device=dev),
            window_sum=torch.zeros((B, self._C, N), dtype=torch.int32, device=dev),
            rate_memory=torch.zeros((B, N if self._mem_a is not None else 0),
                                    dtype=torch.float32, device=dev),
            productive=torch.zeros((B, N), dtype=torch.int32, device=dev),
            r_int=r_int.to(dtype=torch.float64, device=dev),
            placement=placement,
            sight=sight,
        )

    def reset(
        self,
        state: SwarmState,
        mask: torch.Tensor,
        initial_pl: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        """Reset, in place, the swarms where ``mask`` (B bool) is set; the others go on.

        ``initial_pl`` (B x N bool), if given, replaces the config's initial PLs for the
        swarms being reset (one initial mode configuration per swarm). ``generator`` draws
        new placements, as in :meth:`init`.
        """
        B = state.batch_size
        mask = torch.as_tensor(mask, dtype=torch.bool, device=self.device)
        if mask.shape != (B,):
            raise ValueError(f"mask has shape {tuple(mask.shape)}: must be ({B},)")
        if initial_pl is not None:
            initial_pl = torch.as_tensor(initial_pl, dtype=torch.bool, device=self.device)
            if initial_pl.shape != (B, self.cfg.N):
                raise ValueError(
                    f"initial_pl has shape {tuple(initial_pl.shape)}: must be ({B}, {self.cfg.N})"
                )
        # a fresh state for the swarms being reset only: the spatial model draws their
        # placements and builds their line-of-sight tables, which the others keep
        rows = mask.nonzero().squeeze(1)
        if rows.numel() == 0:
            return
        fresh = self._fresh(rows.numel(), generator,
                            None if initial_pl is None else initial_pl[rows],
                            None if self.r_int is None else self.r_int[rows])
        state.assign(rows, fresh)

    def _random_modes(self, B: int, generator: torch.Generator):
        """Modes, errors and ages of ``initial_state="random"`` for B swarms."""
        N, dev = self.cfg.N, self.device
        most = round(self.cfg.random_pl_max * N)
        n_pl = torch.randint(0, most + 1, (B, 1), generator=generator, device=dev)
        # the n_pl robots of lowest rank in a random order are PLs: a uniform subset
        rank = torch.rand((B, N), generator=generator, device=dev).argsort(dim=1).argsort(dim=1)
        pl = rank < n_pl
        p_lost = torch.rand((B, 1), generator=generator, device=dev)
        u = torch.rand((B, N), generator=generator, device=dev)
        lost = ~pl & (torch.rand((B, N), generator=generator, device=dev) < p_lost)
        err, age = self.loss_model.start(lost, u)
        err.masked_fill_(pl, 0.0)
        age.masked_fill_(pl, 0.0)
        return torch.where(pl, PL, DR), err, age

    # --- one step -------------------------------------------------------------------------
    def draw(self, state: SwarmState, generator: torch.Generator) -> Draws:
        """All the randomness of the next step, for every swarm of ``state``."""
        B, N = state.batch_size, self.cfg.N
        loss = self.loss_model.draw(B, generator)
        if self._exponential_pd and self._tau_p is not None:
            seconds = torch.empty((B, N), device=self.device).exponential_(
                1.0, generator=generator
            ).mul_(self._tau_p)
            pd_steps = seconds.div_(self.cfg.dt).ceil_().clamp_(min=1)
        elif self._exponential_pd:
            seconds = torch.empty((B, N), device=self.device).exponential_(
                self.cfg.r_p, generator=generator
            )
            pd_steps = seconds.div_(self.cfg.dt).ceil_().clamp_(min=1)
        else:
            pd_steps = self._pd_fixed.get(B)
            if pd_steps is None:
                steps = torch.tensor(self.cfg.tau_p_steps_per_agent, dtype=torch.float32,
                                     device=self.device)
                pd_steps = steps.repeat(B, 1)
                self._pd_fixed[B] = pd_steps
        a, b, valid = self.interaction_model.draw(state, generator)
        if not self._spatial and a.shape[1] > self._window_max:
            raise RuntimeError(
                f"{a.shape[1]} interaction events in one step overflow the "
                f"{self._window_dtype} window counters; lower dt"
            )
        fix = None
        if self._fix_sigma is not None:  # drawn last: a perfect-fix config draws as before
            fix = torch.randn((B, N), generator=generator, device=self.device)
            fix = fix.abs_().mul_(self._fix_sigma)
        estimate = None
        if self._estimate_sigma is not None:
            estimate = torch.randn((B, N), generator=generator, device=self.device)
            estimate = estimate.mul_(self._estimate_sigma)
        fail = None
        if self._p_fail is not None:
            fail = torch.rand((B, N), generator=generator, device=self.device)
        return Draws(loss=loss, pd_steps=pd_steps, ev_a=a, ev_b=b, ev_valid=valid, fix=fix,
                     estimate=estimate, fail=fail)

    def step(
        self, state: SwarmState, switch: torch.Tensor, generator: torch.Generator,
        validate: bool = True,
    ) -> StepResult:
        """Draw and apply one step; ``switch`` is a (B, N) tensor on the simulator's device,
        bool or 0/1 numbers. It is checked before anything is drawn or changed;
        ``validate=False`` skips the check, for callers that built it themselves."""
        if validate:
            self.check_switch(state, switch)
        return self.apply(state, switch, self.draw(state, generator), validate=False)

    def check_switch(self, state: SwarmState, switch) -> None:
        """Refuse a switch tensor of the wrong type, shape, device or values."""
        if not isinstance(switch, torch.Tensor):
            raise ValueError(f"switch must be a torch.Tensor of shape ({state.batch_size}, "
                             f"{self.cfg.N}), got {type(switch).__name__}")
        if tuple(switch.shape) != (state.batch_size, self.cfg.N):
            raise ValueError(f"switch has shape {tuple(switch.shape)}: must be "
                             f"({state.batch_size}, {self.cfg.N}), one value per swarm and robot")
        if switch.device != self.device:
            raise ValueError(f"switch is on {switch.device}, the simulator on {self.device}")
        if switch.dtype != torch.bool:
            if switch.is_complex() or not bool(((switch == 0) | (switch == 1)).all()):
                raise ValueError("switch must be bool or hold only 0 (keep) and 1 (switch)")

    def apply(self, state: SwarmState, switch: torch.Tensor, draws: Draws,
              validate: bool = True) -> StepResult:
        """Advance every swarm of ``state`` by one step, in place (see the module doc);
        ``switch`` is checked first as in :meth:`step` unless ``validate=False``."""
        if validate:
            self.check_switch(state, switch)
        if self._fix_sigma is not None and draws.fix is None:
            raise ValueError("this config has fix_noise > 0: the draws need a fix residual "
                             "per robot (Draws.fix), as Simulator.draw gives them")
        if self._estimate_sigma is not None and draws.estimate is None:
            raise ValueError("this config has estimate_noise > 0: the draws need a measurement "
                             "noise per robot (Draws.estimate), as Simulator.draw gives them")
        if self._p_fail is not None and draws.fail is None:
            raise ValueError("this config has failure_rate > 0: the draws need a uniform per "
                             "robot (Draws.fail), as Simulator.draw gives them")
        s = state
        if switch.dtype != torch.bool:
            switch = switch.to(torch.bool)
        if self._fails:
            switch = switch & ~s.failed  # a failed robot does nothing

        # 1. switching
        if not self._skip_idle or bool(switch.any()):
            to_pd = switch & (s.mode == DR)
            to_dr = switch & (s.mode == PL)
            s.mode.masked_fill_(to_pd, PL_DAGGER).masked_fill_(to_dr, DR)
            s.pd_needed = torch.where(to_pd, draws.pd_steps, s.pd_needed)
            s.err.masked_fill_(to_dr, 0.0)
            s.age.masked_fill_(to_dr, 0)
            if self._fix_sigma is not None:
                s.residual.masked_fill_(to_dr, 0.0)

        # 2. error growth of dead reckoners
        dr = s.mode == DR
        self.loss_model.advance(s, dr, draws.loss)

        # 3. interactions
        if draws.ev_a.shape[1] > 0:
            counts, pairs = self._interact(s, dr, draws)
        else:
            counts, pairs = None, None

        # 4. PL_dagger -> PL
        pd = s.mode == PL_DAGGER
        if not self._skip_idle or bool(pd.any()):
            s.pd_elapsed += pd
            done = pd & (s.pd_elapsed >= s.pd_needed)
            s.mode.masked_fill_(done, PL)
            s.err.masked_fill_(done, 0.0)
            s.pd_elapsed.masked_fill_(done, 0)

        # windows: this step's counts replace those of the step that leaves the window
        B = s.batch_size
        flat = s.window.view(B * self._W, self._C, self.cfg.N)
        base = self._slot_base.get(B)
        if base is None:
            base = self._slot_base[B] = torch.arange(0, B * self._W, self._W, device=self.device)
        slot = s.t % self._W + base
        s.window_sum -= flat.index_select(0, slot)
        if counts is None:
            flat.index_fill_(0, slot, 0)
        else:
            s.window_sum += counts
            flat.index_copy_(0, slot, counts.to(self._window_dtype))
        if self._mem_a is not None:
            # memory += a * (this step's rate - memory)
            s.rate_memory.mul_(1.0 - self._mem_a)
            if counts is not None:
                s.rate_memory.add_(counts[:, 0], alpha=self._mem_a / self.cfg.dt)
            if self._gossip and pairs is not None:
                self._share_memories(s, *pairs, met=counts[:, 0])
        s.t += 1
        if draws.estimate is not None:  # what the robots' next observation measures
            s.estimate_noise.copy_(draws.estimate)

        # 5-6. failures, then the productivity of the new state (steps 3-5 turn no one into
        # a DR or out of one)
        if self._fails:
            # the step's failures: at the rate's chance, or at the end of their step
            if draws.fail is not None:
                s.failed |= draws.fail < self._p_fail
            if self._fail_step is not None:
                s.failed |= s.t.view(-1, 1) == self._fail_step
            lost = s.err > self.const.err_thresh
            productive = dr & ~lost & ~s.failed
            code = torch.where(dr, lost, s.mode + 1)
        else:
            productive = dr & (s.err <= self.const.err_thresh)
            code = torch.where(dr, ~productive, s.mode + 1)
        s.productive += productive
        # float64, so that the return sums to <Pi/N> to double precision
        if self._team:
            frac = productive.sum(dim=1, keepdim=True, dtype=torch.float64)
            reward = frac.mul_(self._dt_over_T / self.cfg.N).expand(-1, self.cfg.N)
        else:
            reward = productive.to(torch.float64).mul_(self._dt_over_T)
        return StepResult(reward=reward, truncated=s.t >= self._n_steps, code=code)

    @staticmethod
    def _share_memories(s: SwarmState, ends: torch.Tensor, partner: torch.Tensor,
                        met: torch.Tensor) -> None:
        """``memory_gossip``: each robot's memory becomes the mean of its own and those of
        the robots it met this step (flat swarm * N + robot indices, each meeting seen from
        both ends; ``met`` (B, N) the step's meetings of each robot, its count of all
        interactions), all read before any is written."""
        memory = s.rate_memory.view(-1)
        total = memory.clone().index_add_(0, ends, memory.index_select(0, partner))
        memory.copy_(total.div_(met.reshape(-1).to(memory.dtype).add_(1.0)))

    def _interact(self, s: SwarmState, dr: torch.Tensor, draws: Draws):
        """Apply the step's events; returns the (B, C, N) counts (all, effective, and with
        observe_corrective a DR's meetings with a PL) and the events' (ends, partners), flat
        swarm * N + robot indices, each event seen from both of its robots."""
        B, N = s.batch_size, self.cfg.N
        # only the events that happen, on flat (swarm * N + robot) indices: in a sweep over
        # r_int most padded slots of the slow swarms are empty
        M = draws.ev_valid.shape[1]
        slot = draws.ev_valid.view(-1).nonzero().squeeze(1)
        swarm = torch.div(slot, M, rounding_mode="floor") * N
        a = draws.ev_a.reshape(-1).index_select(0, slot) + swarm
        b = draws.ev_b.reshape(-1).index_select(0, slot) + swarm
        # each event seen from both of its robots: "end" and "partner"
        if self._fails:  # a failed robot meets no one
            alive = ~s.failed.view(-1)
            keep = alive.index_select(0, a) & alive.index_select(0, b)
            a, b = a[keep], b[keep]
        ends = torch.cat([a, b])
        partner = torch.cat([b, a])
        mode = s.mode.view(-1)
        mode_end, mode_partner = mode.index_select(0, ends), mode.index_select(0, partner)
        if self._smart:
            eligible = dr
        else:
            eligible = dr & (s.err > self.const.err_thresh)
        fix = (mode_partner == PL) & eligible.view(-1).index_select(0, ends)
        # effective: a DR with a PL or PL_dagger, i.e. exactly one of the two is a DR
        effective = (mode_end == DR) ^ (mode_partner == DR)

        rows = [torch.ones_like(fix), effective]
        if self._C == 3:  # a DR meeting a PL, whatever its lost flag
            rows.append((mode_end == DR) & (mode_partner == PL))
        rows.append(fix)
        values = torch.stack(rows).to(torch.int32)
        counts = torch.zeros((len(rows), B * N), dtype=torch.int32, device=self.device)
        counts.index_add_(1, ends, values)
        counts = counts.view(len(rows), B, N).transpose(0, 1)
        corrected = counts[:, -1] > 0
        if draws.fix is None:
            s.err.masked_fill_(corrected, 0.0)
        else:
            # a noisy fix: the residual replaces the error, and the loss model grows on it
            s.err = torch.where(corrected, draws.fix, s.err)
            s.residual = torch.where(corrected, draws.fix, s.residual)
        s.age.masked_fill_(corrected, 0)
        return counts[:, :-1], (ends, partner)

    # --- the spatial model ---------------------------------------------------------------
    def positions(self, state: SwarmState) -> torch.Tensor:
        """(B, N, 3) sensor positions now, metres (spatial interactions only)."""
        self._require_spatial("positions")
        return self.interaction_model.positions(state)

    def visible(self, state: SwarmState) -> torch.Tensor:
        """(B, N, N) bool line of sight now (spatial interactions only)."""
        self._require_spatial("visible")
        return self.interaction_model.visible(state)

    def _require_spatial(self, what: str) -> None:
        if not self._spatial:
            raise ValueError(
                f"{what}() needs interactions='spatial'; this config has {self.cfg.interactions!r}"
            )

    # --- what the robots see ----------------------------------------------------------------
    def agent_state(self, state: SwarmState) -> torch.Tensor:
        """B x N int64 :class:`AgentState` codes."""
        dr = state.mode == DR
        return torch.where(dr, state.err > self.const.err_thresh, state.mode + 1)

    def gamma(self, state: SwarmState) -> torch.Tensor:
        """B x N disorientation gamma = 1 - exp(-|dp| / dp0)."""
        return -torch.expm1(state.err * self._neg_inv_dp0)

    def estimated_error(self, state: SwarmState) -> torch.Tensor:
        """B x N error each robot believes it has, metres: m |delta p| plus the step's
        measurement noise, at least 0 (``estimate_bias``, ``estimate_noise``); a PL knows
        its position, 0. Without them, the true error."""
        if not self._estimated:
            return state.err
        est = torch.addcmul(state.estimate_noise, state.drift_factor, state.err).clamp_(min=0.0)
        return est.masked_fill_(state.mode == PL, 0.0)

    def rates(self, state: SwarmState) -> torch.Tensor:
        """B x C x N windowed interaction rates (all, effective, and with
        ``observe_corrective`` a DR's meetings with a PL), 1/s: the count in the last
        window divided by the time the window covers so far, min(t, tau_window) (zero at
        t = 0)."""
        covered = torch.clamp(state.t, min=1, max=self._W).to(torch.float32).mul_(self.cfg.dt)
        return state.window_sum / covered.view(-1, 1, 1)

    @property
    def rate_high(self) -> float:
        """The largest windowed rate (1/s) an observation can hold. In one step a robot
        counts at most ``per_step`` interactions: in the spatial model one per partner in
        sight (N - 1), in the well-mixed models the window counter's limit, which
        :meth:`draw` refuses to exceed. The rate is the window's count over the time it
        covers, so it is at most ``per_step / dt`` (reached only by a robot in every event
        of every step)."""
        if self._spatial:
            per_step = self.cfg.N - 1
        elif self.cfg.interactions == "periodic":
            # a fixed schedule: at most ceil(r_int * dt) events in any step
            per_step = min(self._window_max, math.ceil(self._max_rate * self.cfg.dt))
        else:
            per_step = self._window_max
        return float(per_step) / self.cfg.dt

    def memory_rate(self, state: SwarmState) -> torch.Tensor:
        """B x N rate of all interactions under the exponential memory of ``tau_memory``,
        1/s: sum over past steps k of a (1 - a)^(t - k) count_k / dt, a = 1 - exp(-dt /
        tau_memory), divided by the weight those t steps hold, 1 - (1 - a)^t, so that it
        is a weighted average of the rates so far (zero at t = 0)."""
        if self._mem_a is None:
            raise ValueError("memory_rate() needs a config with tau_memory")
        steps = state.t.to(torch.float64)
        weight = -torch.expm1(steps * math.log1p(-self._mem_a))
        weight = torch.where(steps > 0, weight, torch.ones_like(weight))
        return state.rate_memory / weight.to(torch.float32).view(-1, 1)

    def observation_high(self) -> torch.Tensor:
        """(obs_dim,) float32 upper bounds of the observation, on the CPU (every lower bound
        is 0): 1, but :attr:`rate_high` for the rates (the memory's is a weighted average
        of rates, so no higher), a few float32 steps above it since the core's float32
        arithmetic may round up, and the largest factor of the swarm for the columns of
        ``TYPE_FIELDS``."""
        fields = self.cfg.obs_fields
        high = torch.ones(len(fields), dtype=torch.float32)
        rate = torch.tensor(self.rate_high, dtype=torch.float32)
        rate = torch.nextafter(rate, torch.tensor(torch.inf))
        rates = [fields.index(n) for n in RATE_FIELDS if n in fields]
        high[rates] = rate
        if "rate_all_memory" in fields:  # float32 sums and a division: leave a margin
            high[fields.index("rate_all_memory")] = rate * (1 + 1e-4)
        if self._types is not None:
            high[OBS_DIM:OBS_DIM + len(TYPE_FIELDS)] = self._types.max(dim=0).values.cpu()
        return high

    def observe(self, state: SwarmState, code: torch.Tensor | None = None) -> torch.Tensor:
        """B x N x obs_dim float32 observations, in the order of the config's
        ``obs_fields`` (:data:`OBS_FIELDS`, then ``TYPE_FIELDS`` for heterogeneous robots,
        then the ``EXTRA_FIELDS`` the config asks for).

        ``code`` is :meth:`agent_state`, when the caller has it already."""
        if code is None:
            code = self.agent_state(state)
        B, N = code.shape
        progress = (state.pd_elapsed * self._progress_per_step).clamp_(max=1.0)
        rates = self.rates(state)
        time_frac = (state.t.to(torch.float32) / self._n_steps).view(B, 1, 1).expand(B, N, 1)
        features = self._code_features.index_select(0, code.view(-1)).view(B, N, 4)
        if self._estimated:
            # gamma and lost from the robot's estimate; its mode it knows
            est = self.estimated_error(state)
            gamma = -torch.expm1(est * self._neg_inv_dp0)
            features[..., 0] = ((state.mode == DR) & (est > self.const.err_thresh)).float()
        else:
            gamma = self.gamma(state)
        parts = (
            gamma.unsqueeze(2),
            features,
            progress.unsqueeze(2),
            rates[:, :2].transpose(1, 2),
            time_frac,
        )
        if self._types is not None:
            parts += (self._types.expand(B, N, 2),)
        if self._C == 3:
            parts += (rates[:, 2:].transpose(1, 2),)
        if self._mem_a is not None:
            parts += (self.memory_rate(state).unsqueeze(2),)
        return torch.cat(parts, dim=2)

    def action_mask(self, state: SwarmState) -> torch.Tensor:
        """B x N x 2 int8: keep is always allowed, switch is not during PL_dagger (nor for
        a failed robot)."""
        can_switch = state.mode != PL_DAGGER
        if self._fails:
            can_switch &= ~state.failed
        can_switch = can_switch.to(torch.int8)
        return torch.stack([torch.ones_like(can_switch), can_switch], dim=2)

    def productivity(self, state: SwarmState) -> torch.Tensor:
        """B x N productivity so far: steps spent DR_NotLost over the episode's steps.

        At truncation its mean over robots is the episode's <Pi/N>, the team return."""
        return state.productive.to(torch.float64) / self._n_steps

    def global_state(
        self, state: SwarmState, obs: torch.Tensor | None = None, code: torch.Tensor | None = None
    ) -> torch.Tensor:
        """B x (N * obs_dim + 4) float32: every robot's observation, then the fraction of
        the swarm in each AgentState (for centralized critics)."""
        if code is None:
            code = self.agent_state(state)
        if obs is None:
            obs = self.observe(state, code)
        fractions = self._code_one_hot[code].mean(dim=1)
        return torch.cat([obs.flatten(1), fractions], dim=1)
