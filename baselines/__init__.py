"""Baseline policies of the paper (arXiv 2411.09493, sections 4-5), one per module.

- :class:`FixedModes` (``fixed``): a given number of PLs, nobody switches (eq. 2);
- :class:`OptimalFixed` (``optimal_fixed``): N_PL from eq. (3), the better integer by eq. (2);
- :class:`IndividualSwitching` (``individual``): a lost DR switches at once, a PL switches
  back at once (eq. 6);
- :class:`AdaptiveSwitching` (``adaptive``): a lost DR or a PL switches at rate
  r_MS = alpha / r_hat, r_hat its windowed interaction rate (eqs. 7-8);
- :class:`FeedbackSwitching` (``feedback``, beyond the paper): a lost DR switches at a fixed
  rate only while its effective rate is below one threshold, a PL switches back only while
  its own is below another; its parameters come from :func:`baselines.feedback.search`;
- :class:`OnGrid` (beyond the paper): any of them deciding only every k steps, as a
  learned policy trained with an action repeat does;
- :class:`Mixture` (beyond the paper): a share of the robots on one rule, the rest on
  another, to measure what a swarm split between regimes costs;
- :class:`RegimeSwitching` (beyond the paper): individual switching or a feedback rule,
  by the r_int a robot reads from the observation columns beyond the paper's
  (``observe_corrective``, ``tau_memory``).

Each acts on the batched observation of :meth:`sacrifice_env.Simulator.observe`, exactly what
a learned policy sees (see :class:`Policy`), and on the PettingZoo env through
:func:`pettingzoo_actions`::

    import torch
    from baselines import AdaptiveSwitching, OptimalFixed, pettingzoo_actions
    from sacrifice_env import make_config, sacrifice_v0

    fields = dict(r_int=3.0, T=100.0)
    policy = OptimalFixed()  # or AdaptiveSwitching(alpha=1.0), ...
    initial_pl = policy.initial_pl(make_config("meanfield", **fields))
    if initial_pl is not None:  # None: the policy keeps the config's initial PLs
        fields["initial_pl"] = initial_pl
    env = sacrifice_v0.parallel_env(preset="meanfield", **fields)
    policy.reset(env.config, B=1, generator=torch.Generator().manual_seed(1))
    observations, infos = env.reset(seed=0)
    episode_return = 0.0
    while env.agents:
        actions = pettingzoo_actions(policy, observations, env.agents)
        observations, rewards, terminations, truncations, infos = env.step(actions)
        episode_return += rewards["robot_0"]  # sums to <Pi/N>

On the batched core, :func:`with_initial_pl` gives the config to build the simulator from
(``sacrifice_env.evaluate.evaluate`` runs this loop and summarizes it)::

    from baselines import with_initial_pl
    from sacrifice_env import Simulator

    B = 64  # swarms in one batch
    cfg = with_initial_pl(policy, make_config("meanfield", r_int=3.0, T=100.0))
    sim = Simulator(cfg)
    state = sim.init(B)
    policy.reset(cfg, B, torch.Generator().manual_seed(1))
    generator = torch.Generator().manual_seed(0)
    code = sim.agent_state(state)
    for _ in range(cfg.n_steps):
        code = sim.step(state, policy.act(sim.observe(state, code)), generator).code
"""

from .adaptive import AdaptiveSwitching
from .base import Policy, pettingzoo_actions, with_initial_pl
from .feedback import FeedbackSwitching
from .fixed import FixedModes
from .grid import OnGrid
from .individual import IndividualSwitching
from .mixture import Mixture
from .optimal_fixed import OptimalFixed
from .regime import RegimeSwitching

BASELINES: dict[str, type[Policy]] = {
    "fixed": FixedModes,
    "optimal_fixed": OptimalFixed,
    "individual": IndividualSwitching,
    "adaptive": AdaptiveSwitching,
    "feedback": FeedbackSwitching,
}
"""The baselines by name (their ``name`` attribute)."""

__all__ = [
    "BASELINES",
    "AdaptiveSwitching",
    "FeedbackSwitching",
    "FixedModes",
    "IndividualSwitching",
    "Mixture",
    "OnGrid",
    "OptimalFixed",
    "Policy",
    "RegimeSwitching",
    "pettingzoo_actions",
    "with_initial_pl",
]
