"""A native TorchRL env over the batched core: ``batch_size=[B]``, one group ``"agents"``.

Keys, as TorchRL's multi-agent envs (VmasEnv) lay them out:

- ``("agents", "observation")`` (B, N, D) float32, the order of the config's ``obs_fields``
  (``OBS_FIELDS``, D = OBS_DIM, then ``TYPE_FIELDS`` for heterogeneous robots and the
  ``EXTRA_FIELDS`` of ``observe_corrective`` and ``tau_memory``);
- ``("agents", "action_mask")`` (B, N, 2) bool, switch forbidden in PL_dagger;
- ``"state"`` (B, N * D + 4) float32, the global state for centralized critics;
- ``("agents", "action")`` (B, N) int64, 0 keep, 1 switch (Categorical(2));
- ``("agents", "reward")`` (B, N, 1) float32, the team (or individual) reward of the core;
- ``"done"``, ``"terminated"``, ``"truncated"`` (B, 1) and the same under ``"agents"``
  (B, N, 1): truncation at T, never termination, except with failures (beyond the paper):
  a failed robot is terminated under ``"agents"`` from its failure on (the batch keeps
  its shape; its actions are ignored and its action mask allows only keep), and a swarm
  whose robots have all failed is terminated. ``train/`` does not train with failures.

A partial reset through ``"_reset"`` (B, 1) resets only the marked swarms. Seeding goes
through ``set_seed``; the env draws only from its own ``torch.Generator``.

``decision_steps=k`` (default 1) makes one env step k steps of the core: the action acts
at the first (a switch is a switch, not held), the robots keep their modes for the other
k - 1, and the reward is the sum over the k steps, so the return is still <Pi/N>. A swarm
that reaches T within the k steps stops there. Learning then
works on decisions a fixed interval apart, which shortens the horizon by k.

``reward_scale="optimum"`` (beyond the paper, a training aid; default ``"none"``) divides
each swarm's reward by the analytic optimum (eqs. 2-8, :func:`analytic.analytic_optimum`
at the config's N, r_L and tau_p) at that swarm's own r_int, so that its return is its
fraction of the optimum, the quantity the results report. Under ``r_int_range`` it makes
a shortfall of 10% weigh the same at every r_int; for one swarm it only rescales the
reward, which changes no optimal policy. Well-mixed configs with a constant r_int only.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .analytic import analytic_optimum
from .config import SwarmConfig, make_config
from .core import Simulator, check_seed

REWARD_SCALES = ("none", "optimum")


def check_reward_scale(reward_scale: str, cfg: SwarmConfig) -> None:
    """Refuse a ``reward_scale`` unknown or not applicable to ``cfg``."""
    if reward_scale not in REWARD_SCALES:
        raise ValueError(f"reward_scale={reward_scale!r} unknown: must be one of {REWARD_SCALES}")
    if reward_scale == "optimum" and (cfg.spatial or cfg.r_int_schedule is not None):
        raise ValueError("reward_scale='optimum' divides each swarm's reward by the mean-field "
                         "optimum at its r_int: it needs a well-mixed config whose r_int is "
                         "constant over the episode (no spatial model, no r_int_schedule)")


class SacrificeEnv(EnvBase):
    """``SacrificeEnv(batch_size=64, preset="meanfield", r_int=1.0, device="cpu")``."""

    def __init__(
        self,
        batch_size: int = 1,
        preset: str | None = "paper_abm",
        device: str | torch.device = "cpu",
        config: SwarmConfig | None = None,
        decision_steps: int = 1,
        reward_scale: str = "none",
        **fields: Any,
    ) -> None:
        if not isinstance(batch_size, int) or isinstance(batch_size, bool) or batch_size < 1:
            raise ValueError(f"batch_size={batch_size!r} out of range: must be an int >= 1")
        if not isinstance(decision_steps, int) or isinstance(decision_steps, bool) or decision_steps < 1:
            raise ValueError(f"decision_steps={decision_steps!r} out of range: must be an int >= 1")
        self.decision_steps = decision_steps
        if config is not None and fields:
            raise ValueError("give a config or config fields, not both")
        self.config = config if config is not None else make_config(preset, **fields)
        check_reward_scale(reward_scale, self.config)
        self.reward_scale = reward_scale
        self._scale = None  # (B,) 1 / optimum per swarm, under reward_scale="optimum"
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.sim = Simulator(self.config, self.device)
        self._generator = torch.Generator(device=self.device)
        self._generator.seed()
        self._swarms = None
        # the one group and its agents, named as in the PettingZoo env (the attribute
        # TorchRL's VmasEnv and PettingZooWrapper have, which multi-agent code reads)
        self.group_map = {"agents": [f"robot_{i}" for i in range(self.config.N)]}
        self._make_specs()

    def _make_specs(self) -> None:
        B, N = self.batch_size[0], self.config.N
        dev = self.device
        high = self.sim.observation_high()
        D = high.numel()  # obs_dim: OBS_DIM, or more with heterogeneous robots
        state_high = torch.cat([high.repeat(N), torch.ones(4)])
        self.observation_spec = Composite(
            agents=Composite(
                observation=Bounded(low=torch.zeros(B, N, D), high=high.expand(B, N, D),
                                    shape=(B, N, D), dtype=torch.float32, device=dev),
                action_mask=Categorical(n=2, shape=(B, N, 2), dtype=torch.bool, device=dev),
                shape=(B, N),
            ),
            state=Bounded(low=torch.zeros(B, state_high.numel()), high=state_high.expand(B, -1),
                          shape=(B, state_high.numel()), dtype=torch.float32, device=dev),
            shape=(B,),
            device=dev,
        )
        self.action_spec = Composite(
            agents=Composite(action=Categorical(n=2, shape=(B, N), dtype=torch.int64, device=dev),
                             shape=(B, N)),
            shape=(B,),
            device=dev,
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded(shape=(B, N, 1), dtype=torch.float32, device=dev),
                             shape=(B, N)),
            shape=(B,),
            device=dev,
        )
        flag = lambda *shape: Categorical(n=2, shape=shape, dtype=torch.bool, device=dev)  # noqa: E731
        self.done_spec = Composite(
            done=flag(B, 1), terminated=flag(B, 1), truncated=flag(B, 1),
            agents=Composite(done=flag(B, N, 1), terminated=flag(B, N, 1),
                             truncated=flag(B, N, 1), shape=(B, N)),
            shape=(B,),
            device=dev,
        )

    def _set_seed(self, seed: int | None) -> None:
        seed = check_seed(seed)
        if seed is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(seed)

    def _inverse_optimum(self, r_int: torch.Tensor) -> torch.Tensor:
        """1 / the analytic optimum at each of these rates, float32, once per distinct rate."""
        cfg = self.config
        rates, where = torch.unique(r_int.to(torch.float64).cpu(), return_inverse=True)
        optimum = analytic_optimum(cfg.N, cfg.r_L, rates.numpy(), cfg.tau_p).productivity
        inverse = torch.as_tensor(1.0 / optimum, dtype=torch.float32).reshape(-1)
        return inverse[where].to(self.device)

    def _observation(self, code: torch.Tensor | None = None) -> dict:
        obs = self.sim.observe(self._swarms, code)
        return {
            ("agents", "observation"): obs,
            ("agents", "action_mask"): self.sim.action_mask(self._swarms).to(torch.bool),
            "state": self.sim.global_state(self._swarms, obs, code),
        }

    def _flags(self, truncated: torch.Tensor) -> dict:
        B, N = self.batch_size[0], self.config.N
        top = truncated.view(B, 1)
        # the shared flag expanded to the agents' shape, as TorchRL's GAE expects per agent
        per_agent = top.unsqueeze(1).expand(B, N, 1).clone()
        if self.config.fails:
            # a failed robot is terminated; the swarm, once every robot has failed
            failed = self._swarms.failed.unsqueeze(-1)
            every = failed.all(dim=1)
            return {"done": top | every, "terminated": every.clone(), "truncated": top.clone(),
                    ("agents", "done"): per_agent | failed, ("agents", "terminated"): failed.clone(),
                    ("agents", "truncated"): per_agent.clone()}
        zeros, zeros_agents = torch.zeros_like(top), torch.zeros_like(per_agent)
        return {"done": top, "terminated": zeros, "truncated": top.clone(),
                ("agents", "done"): per_agent, ("agents", "terminated"): zeros_agents,
                ("agents", "truncated"): per_agent.clone()}

    @torch.no_grad()
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        mask = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
            if mask is None:
                nested = tensordict.get(("agents", "_reset"), None)
                mask = None if nested is None else nested.reshape(B, -1).any(dim=1)
        if self._swarms is None or mask is None:
            self._swarms = self.sim.init(B, self._generator)
            if self.reward_scale == "optimum":
                self._scale = self._inverse_optimum(self._swarms.r_int)
        else:
            mask = mask.reshape(B).to(self.device)
            self.sim.reset(self._swarms, mask, generator=self._generator)
            if self.reward_scale == "optimum":
                self._scale[mask] = self._inverse_optimum(self._swarms.r_int[mask])
        out = self._observation()
        out.update(self._flags(self._swarms.t >= self.config.n_steps))
        return self._pack(out)

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._swarms is None:
            raise RuntimeError("step() called before reset()")
        action = tensordict.get(("agents", "action"), None)
        if action is None:
            raise ValueError('the tensordict has no ("agents", "action") to step with')
        if action.shape[-1] == 2 and action.dim() == 3:  # one-hot actions
            action = action.argmax(-1)
        # the core checks the action's shape, device and 0/1 values before it draws anything
        result = self.sim.step(self._swarms, action, self._generator)
        switch = action.to(torch.bool)
        reward, truncated = result.reward, result.truncated
        code = result.code
        if self.decision_steps > 1:
            reward = reward.clone()
            keep = torch.zeros_like(switch)
            for _ in range(self.decision_steps - 1):
                if bool(truncated.all()):
                    break
                if not bool(truncated.any()):  # the usual case: every swarm steps on
                    sub = self.sim.step(self._swarms, keep, self._generator, validate=False)
                    reward += sub.reward
                    truncated, code = sub.truncated, sub.code
                    continue
                # a swarm that reached T stops there: step the others only
                rows = (~truncated).nonzero().squeeze(1)
                swarms = self._swarms.select(rows)
                sub = self.sim.step(swarms, keep[rows], self._generator, validate=False)
                self._swarms.assign(rows, swarms)
                reward[rows] += sub.reward
                truncated, code = truncated.clone(), code.clone()
                truncated[rows], code[rows] = sub.truncated, sub.code
        out = self._observation(code)
        reward = reward.to(torch.float32)
        if self._scale is not None:
            reward = reward * self._scale.view(-1, 1)
        out[("agents", "reward")] = reward.unsqueeze(-1)
        out.update(self._flags(truncated))
        return self._pack(out)

    def _pack(self, out: dict) -> TensorDictBase:
        """A tensordict of batch [B] whose "agents" entry has batch [B, N]."""
        agents = {k[1]: v for k, v in out.items() if isinstance(k, tuple)}
        root = {k: v for k, v in out.items() if not isinstance(k, tuple)}
        B, N = self.batch_size[0], self.config.N
        root["agents"] = TensorDict(agents, batch_size=(B, N), device=self.device)
        return TensorDict(root, batch_size=self.batch_size, device=self.device)
