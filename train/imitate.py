"""A run's start from a hand-designed rule (``--imitate``): the untrained actor is fit to
the rule's switching probabilities before MAPPO's first iteration.

The rule is :class:`baselines.RegimeSwitching`, given as the literal of a dict,
``{"pools": {r_int: (switch_rate, dr_below, pl_below), ...}, "crossover": r}``, with an
optional ``"estimate": "window"`` for the rule that reads the paper's columns alone. The rule
plays ``IMITATE_EPISODES`` whole episodes of every training swarm (the training config, its
reset distributions included) on the run's decision grid, switching at each decision with
the probability its rate gives over the decision's length, 1 - exp(-rate * decision
seconds), so that a rule of rates becomes one of the grid. The actor is then fit to those
probabilities, at every robot and decision of the rollouts but those in PL_dagger (whose
action the env ignores), by the cross-entropy between the rule's switching probability and
the actor's, ``--imitate-epochs`` passes of Adam in minibatches of ``IMITATE_BATCH``
decisions. Everything draws from generators of its own seeded from the run's seed, so the
training that follows draws what it would have drawn without it. The critic starts
untrained; ``--critic-warmup`` gives it iterations to learn the cloned rule's values
before the actor moves.
"""

from __future__ import annotations

import ast
import math

import torch

from sacrifice_env import Simulator, SwarmConfig
from sacrifice_env.state import AgentState

IMITATE_EPISODES = 2
IMITATE_BATCH = 256  # decisions of a whole swarm per minibatch
IMITATE_LR = 3e-3
SEED_OFFSET = 5_000  # the rollouts' seed is the run's seed plus this


def parse(text: str) -> dict:
    """``--imitate``'s dict, checked: ``pools`` a non-empty {r_int: (switch_rate,
    dr_below, pl_below)}, ``crossover`` a rate (1/s), ``estimate`` (optional) one of
    ``baselines.regime.ESTIMATES``."""
    try:
        spec = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        spec = None
    if (not isinstance(spec, dict) or not {"pools", "crossover"} <= set(spec)
            or not set(spec) <= {"pools", "crossover", "estimate"}):
        raise ValueError(f"--imitate {text!r}: must be the literal of a dict with the keys "
                         "'pools' ({r_int: (switch_rate, dr_below, pl_below)}) and "
                         "'crossover' (1/s), and optionally 'estimate' ('memory' or "
                         "'window')")
    rule(spec)  # the rule checks its own arguments
    return spec


def rule(spec: dict):
    """The :class:`baselines.RegimeSwitching` that ``spec`` (from :func:`parse`) names."""
    from baselines import FeedbackSwitching, RegimeSwitching

    pools = spec["pools"]
    if not isinstance(pools, dict):
        raise ValueError(f"--imitate pools={pools!r}: must be a dict of r_int to "
                         "(switch_rate, dr_below, pl_below)")
    built = {}
    for r_int, params in pools.items():
        if not isinstance(params, (tuple, list)) or len(params) != 3:
            raise ValueError(f"--imitate pools[{r_int!r}]={params!r}: must be "
                             "(switch_rate, dr_below, pl_below)")
        built[r_int] = FeedbackSwitching(*params)
    return RegimeSwitching(built, spec["crossover"], estimate=spec.get("estimate", "memory"))


def rollout(policy, cfg: SwarmConfig, swarms: int, episodes: int, decision_steps: int,
            seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The rule's own episodes on the decision grid: (observations (D, N, F), switching
    probabilities (D, N), whether the action counts (D, N), not in PL_dagger), one row a
    swarm and decision."""
    sim = Simulator(cfg)
    env_gen = torch.Generator().manual_seed(seed)
    act_gen = torch.Generator().manual_seed(seed + 1)
    seconds = decision_steps * cfg.dt
    obs_rows, probs, counts = [], [], []
    with torch.no_grad():
        for _ in range(episodes):
            state = sim.init(swarms, env_gen)
            policy.reset(cfg, swarms, act_gen)
            code = sim.agent_state(state)
            for step in range(cfg.n_steps):
                if step % decision_steps == 0:
                    obs = sim.observe(state, code)
                    p = -torch.expm1(-policy.rates(obs) * seconds)
                    obs_rows.append(obs)
                    probs.append(p)
                    counts.append(code != AgentState.PL_dagger)
                    switch = torch.rand(p.shape, generator=act_gen) < p
                else:
                    switch = torch.zeros((swarms, cfg.N), dtype=torch.bool)
                code = sim.step(state, switch, env_gen).code
    return torch.cat(obs_rows), torch.cat(probs), torch.cat(counts)


def cross_entropy(net, obs: torch.Tensor, probs: torch.Tensor,
                  counts: torch.Tensor) -> torch.Tensor:
    """The mean cross-entropy, over the robots whose action counts, between the rule's
    switching probability and the actor's (``net``: observations to logits)."""
    log_p = torch.log_softmax(net(obs), dim=-1)
    ce = -(probs * log_p[..., 1] + (1.0 - probs) * log_p[..., 0])
    weight = counts.to(ce.dtype)
    return (ce * weight).sum() / weight.sum().clamp_min(1.0)


def clone(actor, spec: dict, cfg: SwarmConfig, swarms: int, decision_steps: int,
          epochs: int, seed: int) -> list[float]:
    """Fit ``actor`` (of :func:`train.networks.build_modules`) to the rule of ``spec`` on
    its rollouts of ``cfg``; returns the cross-entropy over the rollouts before the fit and
    after each epoch."""
    obs, probs, counts = rollout(rule(spec), cfg, swarms, IMITATE_EPISODES, decision_steps,
                                 seed + SEED_OFFSET)
    net = actor.module[0].module  # the logits network inside the actor
    optim = torch.optim.Adam(net.parameters(), lr=IMITATE_LR)
    order_gen = torch.Generator().manual_seed(seed + SEED_OFFSET + 2)
    with torch.no_grad():
        history = [float(cross_entropy(net, obs, probs, counts))]
    n = obs.shape[0]
    for _ in range(epochs):
        order = torch.randperm(n, generator=order_gen)
        total = 0.0
        for start in range(0, n, IMITATE_BATCH):
            idx = order[start:start + IMITATE_BATCH]
            loss = cross_entropy(net, obs[idx], probs[idx], counts[idx])
            optim.zero_grad()
            loss.backward()
            optim.step()
            total += float(loss.detach()) * len(idx)
        history.append(total / n)
    if not all(math.isfinite(v) for v in history):
        raise FloatingPointError(f"--imitate: the fit diverged (cross-entropy {history})")
    return history
