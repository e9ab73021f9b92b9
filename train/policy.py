"""A trained actor as a policy the evaluation harness and the CLI accept like a baseline."""

from __future__ import annotations

from pathlib import Path

import torch

from baselines import Policy
from sacrifice_env import SwarmConfig

from .mappo import Args, build_modules


class LearnedPolicy(Policy):
    """``LearnedPolicy("runs/mappo/policy.pt")``: the greedy action of a trained actor.

    The actor was trained for N robots; it acts on observations of that many robots."""

    reads_observation = True

    def __init__(self, path: str | Path, greedy: bool = True) -> None:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"policy file {str(path)!r} not found")
        saved = torch.load(path, weights_only=False, map_location="cpu")
        self.args = Args(**saved["args"])
        self.N = saved["config"]["N"]
        self.name = "mappo" if self.args.mappo else "ippo"
        actor, _ = build_modules(self.N, self.args)
        actor.load_state_dict(saved["actor"])
        self._net = actor.module[0].module  # the logits network inside the actor
        self.greedy = greedy
        self._generator: torch.Generator | None = None

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        if cfg.N != self.N:
            raise ValueError(f"this policy was trained for N={self.N} robots, the config has N={cfg.N}")
        self._generator = generator

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        if next(self._net.parameters()).device != obs.device:
            self._net.to(obs.device)
        logits = self._net(obs)
        if self.greedy or self._generator is None:
            return logits.argmax(-1).bool()
        probs = torch.softmax(logits, -1)[..., 1]
        u = torch.rand(probs.shape, generator=self._generator, device=self._generator.device)
        return u.to(obs.device) < probs
