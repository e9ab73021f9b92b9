"""A trained actor as a policy the evaluation harness and the CLI accept like a baseline."""

from __future__ import annotations

from pathlib import Path

import torch

from baselines import Policy
from baselines.grid import DecisionGrid
from sacrifice_env import OBS_FIELDS, SwarmConfig
from sacrifice_env.config import observation_fields

from . import files
from .args import decision_steps, saved_args
from .networks import build_modules


class ActorPolicy(Policy):
    """The actor of :func:`train.networks.build_modules` as a :class:`baselines.Policy`.

    By default it samples its actions, as it did in training: a learned rule that switches
    with a small probability per step (a rate) does not switch at all when made greedy.
    ``greedy=True`` takes the most probable action instead. A policy trained with
    decisions every ``decision_steps`` steps decides on the same grid (a
    :class:`baselines.grid.DecisionGrid`: the first step after ``reset`` and every
    ``decision_steps`` calls of ``act`` after it, as :class:`baselines.OnGrid`) and keeps its
    mode in between. Where :class:`LearnedPolicy` moves the grid to a config of another
    tau_p, its decisions are ``_recut`` times as long as the trained ones (1 otherwise): the
    actor's switching probability p over its trained decision is read as the rate it stands
    for, 1 - (1 - p) ** _recut over the new one, and ``greedy`` switches where that is above
    one half.

    ``events=True`` (beyond the training; an evaluation option) lets a robot decide off the
    grid as well, at the step it is first seen lost and at the step its PL-dagger has
    ended (``mode_PL`` turned on), with the probability of a grid decision; everyone else
    keeps its mode there. It samples every robot at every step, so its draws are not the
    grid's."""

    reads_observation = True

    def __init__(self, actor, N: int, name: str = "learned", greedy: bool = False,
                 decision_steps: int = 1, obs_fields: tuple[str, ...] = OBS_FIELDS,
                 events: bool = False) -> None:
        for field, value in (("greedy", greedy), ("events", events)):
            if not isinstance(value, bool):
                raise ValueError(f"{field}={value!r} out of range: must be True or False")
        self.N = N
        self.obs_fields = tuple(obs_fields)
        self.name = name
        self.greedy = greedy
        self.events = events
        # the columns whose turning on is a robot's event: it is lost, its PL-dagger has ended
        self._event_columns = [self.obs_fields.index("lost"), self.obs_fields.index("mode_PL")]
        self._before: torch.Tensor | None = None
        self._grid = DecisionGrid(decision_steps)
        self._recut = 1.0
        self._net = actor.module[0].module  # the logits network inside the actor
        self._generator: torch.Generator | None = None

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        if cfg.N != self.N:
            raise ValueError(f"this policy was trained for N={self.N} robots, the config has N={cfg.N}")
        # a policy of the paper's columns reads the first ones of a heterogeneous config's
        # observations; one that reads the robots' factors needs them
        if cfg.obs_fields[:len(self.obs_fields)] != self.obs_fields:
            raise ValueError(f"this policy reads the observation columns {list(self.obs_fields)}, "
                             f"the config has {list(cfg.obs_fields)}")
        self._generator = generator
        self._grid.restart()
        self._before = None

    @property
    def decision_steps(self) -> int:
        """Core steps per decision (1: every step)."""
        return self._grid.every

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        on_grid = self._grid.decides()
        if not self.events:
            return self._decide(obs) if on_grid else self._grid.keep(obs)
        now = obs[..., self._event_columns] > 0.5
        before, self._before = self._before, now
        actions = self._decide(obs)
        if on_grid:  # as is the first step after reset, so ``before`` exists off the grid
            return actions
        return actions & (now & ~before).any(-1)

    def _decide(self, obs: torch.Tensor) -> torch.Tensor:
        """Every robot's decision at this step: sampled, or greedy."""
        if next(self._net.parameters()).device != obs.device:
            self._net.to(obs.device)
        logits = self._net(obs)
        if self._recut == 1.0:  # the training's own probabilities, as it sampled them
            probs = torch.softmax(logits, -1)[..., 1]
        else:  # log(1 - p) = -softplus(l1 - l0), exact where p is tiny as well
            gap = logits[..., 1] - logits[..., 0]
            probs = -torch.expm1(-self._recut * torch.nn.functional.softplus(gap))
        if self.greedy:
            return probs > 0.5
        if self._generator is None:
            raise RuntimeError("a sampling policy acts only after reset(cfg, B, generator)")
        u = torch.rand(probs.shape, generator=self._generator, device=self._generator.device)
        return u.to(obs.device) < probs


class LearnedPolicy(ActorPolicy):
    """``LearnedPolicy("results/policies/mappo_meanfield_rint1_seed0.pt")``: a trained actor
    from its ``policy.pt``; named ``mappo`` or ``ippo`` after its training.

    Its decision grid keeps its length in units of tau_p (``--decision-every`` over the
    training's tau_p; the recipe's is tau_p / 50): on a config of the training's tau_p and
    dt it is the training's grid, on another (the meanfield generalist on paper_abm, whose
    tau_p is a tenth of meanfield's) it decides every trained decision x tau_p / trained
    tau_p seconds, to the nearest whole step, with its probabilities recut to that length
    (:class:`ActorPolicy`). Keeping the trained number of steps instead would give the
    trained probabilities to decisions of another length: on paper_abm's dt of 0.02 s,
    meanfield's 8 steps of 0.25 s are 0.16 s, 12.5 times the trained switching rates."""

    def __init__(self, path: str | Path, greedy: bool = False, events: bool = False) -> None:
        path = Path(path)
        # no code runs from the file: tensors, dicts, numbers and strings only
        saved = files.load(path, "policy")
        # policies saved before some options existed record none of them (LEGACY_ARGS)
        self.args = saved_args(saved["args"], path)
        self.config = saved["config"]
        try:
            N, dt = int(self.config["N"]), float(self.config["dt"])
            window = self.config["tau_window"] or 2.0 * self.config["tau_p"]
            heterogeneous = any(self.config.get(k) is not None
                                for k in ("r_L_factor", "tau_p_factor"))
            # configs saved before the options beyond the paper's columns had none of them
            obs_fields = observation_fields(heterogeneous,
                                            bool(self.config.get("observe_corrective", False)),
                                            self.config.get("tau_memory") is not None)
            actor, _ = build_modules(N, self.args, window, obs_fields)
            files.load_into(actor, saved["actor"], path, "the actor")
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            first = (str(err).strip().splitlines() or [type(err).__name__])[0]
            raise files.FileFormatError(f"policy file {str(path)!r} does not hold an actor "
                                        f"of train.mappo ({first})") from None
        super().__init__(actor, N, "mappo" if self.args.mappo else "ippo", greedy,
                         decision_steps(self.args, dt), obs_fields, events)
        self._trained = (self.decision_steps, dt, float(self.config["tau_p"]))

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        super().reset(cfg, B, generator)  # checks the config first
        # on the training's tau_p and dt this is its own grid and a recut of exactly 1
        steps, dt, tau_p = self._trained
        every = max(1, round(steps * dt * cfg.tau_p / tau_p / cfg.dt))
        self._recut = every * cfg.dt / (steps * dt)
        self._grid = DecisionGrid(every)
