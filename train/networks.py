"""The actor and critic networks of MAPPO and IPPO, from TorchRL's modules."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, MaskedCategorical, MultiAgentMLP, ProbabilisticActor

from sacrifice_env import OBS_DIM, OBS_FIELDS
from sacrifice_env.core import RATE_FIELDS

from .args import Args


def rate_columns(obs_fields: tuple[str, ...] = OBS_FIELDS) -> list[int]:
    """The columns that hold interaction rates (1/s): the paper's two, and the
    ``EXTRA_FIELDS`` a config adds."""
    return [i for i, name in enumerate(obs_fields) if name in RATE_FIELDS]


RATE_COLUMNS = rate_columns()


def actor_columns(obs_fields: tuple[str, ...] = OBS_FIELDS,
                  drop: Sequence[str] = ()) -> list[int]:
    """The actor's inputs: everything but the time, so that the learned rule is stationary
    like every baseline's and does not depend on the episode length it was trained with
    (a heterogeneous config's robot factors included), and none of the columns named in
    ``drop`` (``Args.actor_drop``)."""
    allowed = ", ".join(f for f in obs_fields if f != "time_fraction")
    unknown = sorted(set(drop) - set(obs_fields))
    if unknown:
        raise ValueError(f"actor_drop={unknown}: not observation columns of this config; "
                         f"allowed: {allowed}")
    columns = [i for i, name in enumerate(obs_fields)
               if name != "time_fraction" and name not in drop]
    if not columns:
        raise ValueError(f"actor_drop names every column the actor could read ({allowed}): "
                         "keep at least one")
    return columns


class SwarmMeanCritic(nn.Module):
    """A centralised value from the swarm's mean (scaled) observation: an MLP on the
    mean over robots, the one value given to every robot, (..., N, 1)."""

    def __init__(self, hidden: int, obs_dim: int = OBS_DIM) -> None:
        super().__init__()
        self.mlp = MLP(in_features=obs_dim, out_features=1, depth=2, num_cells=hidden,
                       activation_class=nn.Tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        value = self.mlp(obs.mean(dim=-2, keepdim=True))
        return value.expand(*obs.shape[:-1], 1)


class AgentStateCritic(nn.Module):
    """A centralised value per robot from its own (scaled) observation beside the swarm's
    mean one, (..., N, 1): the agent-specific global state of MAPPO, for rewards that
    differ between robots (``reward="individual"``)."""

    def __init__(self, hidden: int, obs_dim: int = OBS_DIM) -> None:
        super().__init__()
        self.mlp = MLP(in_features=2 * obs_dim, out_features=1, depth=2, num_cells=hidden,
                       activation_class=nn.Tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        swarm = obs.mean(dim=-2, keepdim=True).expand_as(obs)
        return self.mlp(torch.cat([obs, swarm], dim=-1))


class ObsScale(nn.Module):
    """log1p on the rates (the columns ``rates``, the paper's two by default), which span
    orders of magnitude (the rest is in [0, 1]), each first multiplied by ``rate_scale``
    (seconds), then the columns in ``keep`` (all of them by default)."""

    def __init__(self, keep: list[int] | None = None, rate_scale: float = 1.0,
                 rates: list[int] | None = None) -> None:
        super().__init__()
        self.keep = keep
        self.rate_scale = rate_scale
        self.rates = RATE_COLUMNS if rates is None else rates

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = obs.clone()
        out[..., self.rates] = torch.log1p(obs[..., self.rates] * self.rate_scale)
        return out if self.keep is None else out[..., self.keep]


def rate_scale(args: Args, window: float) -> float:
    """The factor on the rates before log1p: the window (s) for "count", else 1."""
    return window if args.obs_scale == "count" else 1.0


def build_modules(N: int, args: Args, window: float = 1.0,
                  obs_fields: tuple[str, ...] = OBS_FIELDS):
    """Actor and critic; ``window`` is the config's tau_window (s), which the "count"
    observation scaling multiplies the rates by; ``obs_fields`` the config's observation
    columns (``SwarmConfig.obs_fields``)."""
    scale = rate_scale(args, window)
    columns, obs_dim = actor_columns(obs_fields, args.actor_drop), len(obs_fields)
    rates = rate_columns(obs_fields)
    torch.manual_seed(args.seed)
    policy_mlp = MultiAgentMLP(
        n_agent_inputs=len(columns), n_agent_outputs=2, n_agents=N, centralised=False,
        share_params=True, depth=2, num_cells=args.hidden, activation_class=nn.Tanh)
    # start from a rule that rarely switches: a uniform one throws the swarm into PL_dagger
    # half of the steps, which teaches nothing about the states that matter
    with torch.no_grad():
        last = [k for k in policy_mlp.params.keys(True, True) if k[-1] == "bias"][-1]
        logit = math.log(args.switch_prior / (1.0 - args.switch_prior))
        policy_mlp.params[last].copy_(torch.tensor([0.0, logit]))
    actor_net = nn.Sequential(ObsScale(columns, scale, rates), policy_mlp)
    if args.action_mask:
        dist_keys = {"logits": ("agents", "logits"), "mask": ("agents", "action_mask")}
        dist_class = MaskedCategorical
    else:
        dist_keys, dist_class = [("agents", "logits")], torch.distributions.Categorical
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[("agents", "observation")],
                         out_keys=[("agents", "logits")]),
        in_keys=dist_keys, out_keys=[("agents", "action")], distribution_class=dist_class,
        return_log_prob=True, log_prob_key=("agents", "action_log_prob"))
    # MAPPO: one value of the whole swarm, from its mean observation or from every robot's
    # observation (MultiAgentMLP computes it once and gives it to every agent), or one per
    # robot from its own observation and the swarm's mean; IPPO: each robot's own
    # observation
    if args.mappo and args.critic_input == "mean":
        value_net = SwarmMeanCritic(args.hidden, obs_dim)
    elif args.mappo and args.critic_input == "agent":
        value_net = AgentStateCritic(args.hidden, obs_dim)
    else:
        value_net = MultiAgentMLP(
            n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=N, centralised=args.mappo,
            share_params=True, depth=2, num_cells=args.hidden, activation_class=nn.Tanh)
    critic_net = nn.Sequential(ObsScale(rate_scale=scale, rates=rates), value_net)
    critic = TensorDictModule(critic_net, in_keys=[("agents", "observation")],
                              out_keys=[("agents", "state_value")])
    return actor, critic
