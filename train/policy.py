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
    mode in between."""

    reads_observation = True

    def __init__(self, actor, N: int, name: str = "learned", greedy: bool = False,
                 decision_steps: int = 1, obs_fields: tuple[str, ...] = OBS_FIELDS) -> None:
        self.N = N
        self.obs_fields = tuple(obs_fields)
        self.name = name
        self.greedy = greedy
        self._grid = DecisionGrid(decision_steps)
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

    @property
    def decision_steps(self) -> int:
        """Core steps per decision (1: every step)."""
        return self._grid.every

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        if not self._grid.decides():
            return self._grid.keep(obs)
        if next(self._net.parameters()).device != obs.device:
            self._net.to(obs.device)
        logits = self._net(obs)
        if self.greedy:
            return logits.argmax(-1).bool()
        if self._generator is None:
            raise RuntimeError("a sampling policy acts only after reset(cfg, B, generator)")
        probs = torch.softmax(logits, -1)[..., 1]
        u = torch.rand(probs.shape, generator=self._generator, device=self._generator.device)
        return u.to(obs.device) < probs


class LearnedPolicy(ActorPolicy):
    """``LearnedPolicy("results/policies/mappo_meanfield_rint1_seed0.pt")``: a trained actor
    from its ``policy.pt``; named ``mappo`` or ``ippo`` after its training."""

    def __init__(self, path: str | Path, greedy: bool = False) -> None:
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
                         decision_steps(self.args, dt), obs_fields)
