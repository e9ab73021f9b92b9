"""The interface every baseline implements, and its use on the PettingZoo env.

A policy sees exactly what a learned policy sees: the batched observation of
:meth:`sacrifice_env.Simulator.observe`, ``(B, N, OBS_DIM)`` float32, columns in the order of
:data:`sacrifice_env.OBS_FIELDS`. It never reads the simulator's state. What it needs beyond
the observation (the step ``dt``, a random generator, an initial mode configuration) it gets
from :meth:`Policy.reset` and :meth:`Policy.initial_pl`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

from sacrifice_env import OBS_DIM, OBS_FIELDS, SwarmConfig
from sacrifice_env.state import EXTRA_FIELDS, TYPE_FIELDS

# Observation columns the baselines read, by name, so that a reordering of OBS_FIELDS
# cannot silently make a policy read the wrong quantity.
LOST = OBS_FIELDS.index("lost")
MODE_DR = OBS_FIELDS.index("mode_DR")
MODE_PL_DAGGER = OBS_FIELDS.index("mode_PL_dagger")
MODE_PL = OBS_FIELDS.index("mode_PL")
RATE_ALL = OBS_FIELDS.index("rate_all")
RATE_EFFECTIVE = OBS_FIELDS.index("rate_effective")
TIME_FRACTION = OBS_FIELDS.index("time_fraction")


class Policy:
    """A decentralized mode-switching rule: ``act(observation) -> switch``."""

    name: str = "policy"
    """Short label used in tables and on the command line."""

    reads_observation: bool = True
    """False for a policy whose actions never depend on the observation's values (fixed
    modes): the evaluation harness then hands it an unfilled tensor of the right shape
    instead of building the observation every step."""

    def initial_pl(self, cfg: SwarmConfig) -> int | tuple[int, ...] | None:
        """What this policy needs as ``cfg.initial_pl`` (None: keep the config's)."""
        return None

    def reset(self, cfg: SwarmConfig, B: int, generator: torch.Generator | None = None) -> None:
        """Prepare for an episode of ``B`` swarms of ``cfg``.

        A policy with randomness draws from ``generator`` only (never from torch's global
        generator), so that the episode is reproducible from the seeds of the caller."""

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs`` (B, N, OBS_DIM) float32 -> (B, N) bool, True = switch mode."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def own_generator(generator: torch.Generator | None) -> torch.Generator:
    """``generator``, or one with its own entropy: never torch's global generator, which
    the caller may be seeding."""
    if generator is None:
        generator = torch.Generator()
        generator.seed()
    return generator


# the widths a config's observation can have: the paper's columns, then those of
# heterogeneous robots and of the options beyond them (``SwarmConfig.obs_fields``)
OBS_DIMS = tuple(sorted({OBS_DIM + t + e for t in (0, len(TYPE_FIELDS))
                         for e in range(len(EXTRA_FIELDS) + 1)}))


def check_obs(obs: torch.Tensor) -> None:
    """Raise ValueError unless ``obs`` is a (B, N, D) tensor, D = OBS_DIM, or more with the
    ``TYPE_FIELDS`` of heterogeneous robots and the ``EXTRA_FIELDS`` of the observation
    options after the paper's columns (which the paper's baselines do not read)."""
    if not isinstance(obs, torch.Tensor) or obs.dim() != 3 or obs.shape[2] not in OBS_DIMS:
        shape = tuple(obs.shape) if isinstance(obs, torch.Tensor) else type(obs).__name__
        raise ValueError(f"obs is {shape}: must be a (B, N, D) tensor, D = {OBS_DIM} (the "
                         f"paper's columns), or {OBS_DIMS[-1]} at most with the columns of "
                         f"heterogeneous robots and the observation options")


def with_initial_pl(policy: Policy, cfg: SwarmConfig) -> SwarmConfig:
    """``cfg`` with the initial mode configuration ``policy`` asks for (``cfg`` if none)."""
    initial = policy.initial_pl(cfg)
    return cfg if initial is None else cfg.replace(initial_pl=initial)


def pettingzoo_actions(
    policy: Policy, observations: Mapping[str, np.ndarray], agents: Sequence[str]
) -> dict[str, int]:
    """The actions of ``policy`` for the PettingZoo parallel env, as ``{agent: 0 or 1}``.

    ``agents`` is ``env.agents`` (robot order); their observations (the vectors, or the
    dicts of ``dict_observations=True``) are stacked into one swarm, a (1, N, OBS_DIM)
    batch, as the batched core would give them."""
    if not agents:  # after truncation: nobody left to act
        return {}
    rows = [observations[a] for a in agents]
    if isinstance(rows[0], Mapping):
        rows = [row["observation"] for row in rows]
    batch = torch.from_numpy(np.stack(rows)).unsqueeze(0)
    switch = policy.act(batch)[0].tolist()
    return {a: int(s) for a, s in zip(agents, switch)}
