"""sacrifice_v0: self-organized localization by strategic sacrifice (PettingZoo).

What it models
--------------
A swarm of N robots inspects a structure (Ramshanker, Ko, Nagpal, "Strategic Sacrifice",
arXiv 2411.09493). Each robot is a dead reckoner (DR), productive while not lost but with
an error |dp| that grows, or a perfect localizer (PL), unproductive but able to correct
the DRs it meets. Disorientation is gamma = 1 - exp(-|dp| / dp0); a DR with
gamma > gamma_thresh is lost and unproductive. A DR that switches spends tau_p seconds in
PL_dagger (re-localizing: unproductive, corrects no one) before it becomes a PL; a PL that
switches becomes a DR with zero error. Two interaction models: the well-mixed model of
paper sections 3-5, where interaction events join uniformly random pairs, and the spatial
model of section 6 (presets ``cylinder10`` and ``formation3``), where the robots replay
trajectories on a cylinder, meet only while in line of sight, and their errors replay the
dead-reckoning drift of the dataset (:mod:`sacrifice_env.trajectories`,
:mod:`sacrifice_env.geometry`). The observation, action and reward are the same in both.

Agents: ``robot_0 ... robot_{N-1}``; they never leave before the episode ends.

Action space
------------
``Discrete(2)``: 0 keep the current mode, 1 switch mode. A PL_dagger robot cannot switch:
its action is ignored. With ``dict_observations=True`` each observation carries the action
mask, where PettingZoo's own masked envs put it: ``obs[agent]["action_mask"]``, int8,
``[1, 0]`` while the robot is in PL_dagger and ``[1, 1]`` otherwise (read by PettingZoo's
tests and TorchRL's ``PettingZooWrapper(use_mask=True)``).

Observation space
-----------------
``Box(float32, shape=(9,))`` (the paper's scenarios), per robot:

=====  ====================  ==========  ==============================================
index  name                  range       meaning
=====  ====================  ==========  ==============================================
0      gamma                 [0, 1]      disorientation (frozen in PL_dagger, 0 as PL)
1      lost                  {0, 1}      1 iff DR_Lost
2      mode_DR               {0, 1}      one-hot mode
3      mode_PL_dagger        {0, 1}
4      mode_PL               {0, 1}
5      pl_dagger_progress    [0, 1]      time spent in PL_dagger / its tau_p (capped at 1)
6      rate_all              [0, R]      interactions in the last tau_window, per second
7      rate_effective        [0, R]      effective interactions (a DR with a PL or
                                         PL_dagger, counted for both), per second
8      time_fraction         [0, 1]      t / T
=====  ====================  ==========  ==============================================

Heterogeneous robots (``r_L_factor`` or ``tau_p_factor``, beyond the paper) add two
columns, ``TYPE_FIELDS``: 9 ``r_L_factor`` and 10 ``tau_p_factor``, the robot's own factors
(1 where the config gives none), bounded by the swarm's largest; the space is then (11,).
Two options beyond the paper each append a column after those (``EXTRA_FIELDS``):
``observe_corrective=True`` adds ``rate_corrective``, the robot's meetings with a PL while
it is a DR, per second over tau_window (the effective rate also counts PL_dagger robots,
which correct no one, and keeps what the robot counted in its other modes), and
``tau_memory=S`` adds ``rate_all_memory``, its rate of all interactions under an
exponential memory of S seconds (a weighted average of the rates since reset), which
robots that meet average between them under ``memory_gossip=True``. Both are bounded by R.

The windowed rates divide the count by the time the window covers so far,
min(t, tau_window); both are 0 at t = 0. Their bound R is finite and comes from the config
(:attr:`Simulator.rate_high`): the most interactions one robot can count in a step, over
dt. That is (N - 1) / dt in the spatial model, ceil(r_int * dt) / dt with periodic
interactions (50/s for ``paper_abm``) and the window counter's limit with Poisson ones:
127 / dt (508/s for ``meanfield``, orders of magnitude above the actual rates), or
32767 / dt where r_int * dt > 20.
``dict_observations=True`` makes each observation ``{"observation": <the vector>,
"action_mask": int8 (2,)}`` with a ``Dict`` space. ``state()`` is every robot's observation
(robot order) followed by the fraction of the swarm in each of the four states.

Reward
------
``reward="team"`` (default): every robot gets (#DR_NotLost / N) * dt / T each step, so the
undiscounted return is exactly the paper's productivity <Pi/N> (the time average of the
fraction of not-lost DRs). Example: N = 30, 12 robots not lost, dt = 0.02, T = 200 gives
0.4 * 1e-4 = 4e-5 for the step. ``reward="individual"``: a robot gets dt / T for each step
it ends not lost, its own productivity; the mean over robots of these returns is <Pi/N>.

Infos
-----
Every robot, at reset and at every step, the same keys, plain Python numbers so that
``json.dumps(infos)`` works: ``state`` (an :class:`~sacrifice_env.core.AgentState` code:
0 DR_NotLost, 1 DR_Lost, 2 PL_dagger, 3 PL), ``gamma`` and ``productivity`` (steps spent
not lost so far / steps in the episode: its final value is the robot's share of the
return); with failures, also ``failed`` (True or False). The action mask is not an info:
PettingZoo's tests sample with an info's mask
only as an ndarray, which JSON cannot write, so it lives in the dict observation.

Starting state
--------------
t = 0; the robots of ``initial_pl`` are PL, the others DR with zero error (not lost);
empty interaction windows (``initial_state="paper"``, the default and the start of every
evaluation in the project). For training, two reset distributions are drawn anew at every
``reset`` from the env's generator: ``initial_state="random"`` gives each episode a number
of PLs uniform on 0 .. round(random_pl_max * N) (which robots, at random) and makes each DR
lost with a probability drawn uniformly on [0, 1]; ``r_int_range=(low, high)`` draws the
episode's r_int log-uniformly from the range (well-mixed interactions only), and several
such pairs pick one of them with equal probability first. ``reset``
reads no ``options`` (a dict with keys gives a warning naming them; anything but a dict or
None is an error); its ``seed`` must be None or an int in [0, 2**64 - 1] (numpy ints
too), as Gymnasium requires. The observations, infos and ``state()`` it and ``step``
return are the caller's own arrays: writing into them changes nothing in the env.

Episode end
-----------
No termination, except with failures (``failure_rate``, ``failures``, beyond the paper): a
robot that fails in a step is terminated in it (its reward, observation and infos, with
``"failed": True``, come one last time) and leaves ``agents``, PettingZoo's convention for
agents that die; the others go on, and every robot's reward still counts it as
unproductive. If all fail, the episode ends there. Every robot is truncated after T / dt steps; ``max_cycles``, PettingZoo's
name for that number, may be given instead of ``T`` (``T = max_cycles * dt``). The parallel env raises
``ValueError`` when stepped after that or before ``reset``; the AEC env (``env()``) leaves
call order to PettingZoo's ``OrderEnforcingWrapper``, which asserts before ``reset`` and
warns after the end, and checks each action when its agent takes it (:class:`ActionCheck`):
a live agent's must be 0 or 1, a done agent's None, else ``ValueError`` naming the agent,
the env unchanged.

Arguments
---------
``parallel_env(preset="paper_abm", render_mode=None, device="cpu",
dict_observations=False, **fields)``: ``max_cycles`` or any field
of :class:`~sacrifice_env.config.SwarmConfig` (``N, dt, T, gamma_thresh, dp0, loss, r_L
or tau_L, interactions, r_int or tau_int, collaboration, tau_p, pl_dagger, tau_window,
initial_pl, reward, initial_state, random_pl_max, r_int_range, r_int_schedule, fix_noise,
estimate_bias, estimate_noise, failure_rate, failures, r_L_factor, tau_p_factor``, and for
the spatial model ``trajectories, placement, sensor_height, sensing_range, body_radius,
detection_rate, comm_off``) overrides the preset. ``r_int_schedule=((0, 0.3), (300, 10))``
changes r_int during the episode (piecewise constant, well-mixed interactions only); the
robots do not observe r_int, only its effect on their windowed rates. ``fix_noise``
leaves a residual error after each fix; ``estimate_bias`` and ``estimate_noise`` make the
observation's ``gamma`` and ``lost`` an estimate of the robot's error (the infos' ``state``
stays the truth). ``r_L_factor`` and ``tau_p_factor`` give each robot its own loss rate
and PL_dagger time, and two more observation columns with its own factors. With
``placement="random"`` every ``reset`` draws a new placement of the trajectories (an angle
about the axis and a shift along it per robot) from the env's generator.

Rendering: ``render_mode="ansi"`` returns one text line per step; ``"rgb_array"`` a
640 x 360 RGB frame (spatial configs: the unrolled cylinder, robots coloured by state and
lines of sight drawn; well-mixed configs: the robots on a ring); ``"human"`` shows the
same frame in a matplotlib window. With failures, a failed robot is an ``x`` in the text
line (which then also counts them) and a grey cross in the frame.

Version history
---------------
- v0: first release (well-mixed model). Later added without changing the well-mixed
  dynamics: the spatial model (drift loss, spatial interactions, presets ``cylinder10``
  and ``formation3``), the rgb_array / human renderings, and the reset distributions
  (``initial_state``, ``r_int_range``; their defaults are the old start). Then, for
  third-party trainers: ``max_cycles``, finite rate bounds (they were ``inf``), and
  ``dict_observations``, which now carries the action mask that ``infos`` held (as an
  int8 array, which kept ``json.dumps(infos)`` from working). Then, beyond the paper:
  ``r_int_schedule`` (changing interaction regimes), ``fix_noise`` (noisy fixes) and
  ``estimate_bias`` / ``estimate_noise`` (estimated disorientation) and ``failure_rate`` /
  ``failures`` (agents that fail are terminated and leave) and ``r_L_factor`` /
  ``tau_p_factor`` (heterogeneous robots, with an (11,) observation space), whose defaults
  keep every earlier scenario as it was.
"""

from __future__ import annotations

from numbers import Integral
from typing import Any

import gymnasium
import numpy as np
import torch
from pettingzoo import ParallelEnv
from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec

from . import render
from .config import DEFAULT_PRESET, make_config
from .core import AgentState, Simulator, check_seed

_STATE_CHARS = {
    AgentState.DR_NotLost: "n",
    AgentState.DR_Lost: "L",
    AgentState.PL_dagger: "d",
    AgentState.PL: "P",
}
_FAILED_CHAR = "x"  # a robot that failed for good (failure_rate, failures)


class SacrificeParallelEnv(ParallelEnv):
    """The PettingZoo parallel env: a thin adapter over :class:`Simulator` with B = 1.

    Its methods run under ``torch.inference_mode``: at B = 1 every torch operation costs
    its dispatch overhead, and inference mode cuts a fifth of it. The swarm's tensors are
    then inference tensors, which may be read but not modified outside it."""

    metadata = {
        "name": "sacrifice_v0",
        "render_modes": ["ansi", "rgb_array", "human"],
        "is_parallelizable": True,
        "render_fps": 10,
    }

    def __init__(
        self,
        preset: str | None = DEFAULT_PRESET,
        render_mode: str | None = None,
        device: str | torch.device = "cpu",
        dict_observations: bool = False,
        **fields: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} unknown; valid values: "
                f"{[None] + self.metadata['render_modes']}"
            )
        if not isinstance(dict_observations, (bool, np.bool_)):
            raise ValueError(f"dict_observations={dict_observations!r}: must be True or False")
        self.config = make_config(preset, **fields)
        self.dict_observations = bool(dict_observations)
        self.render_mode = render_mode
        self.sim = Simulator(self.config, device)
        N = self.config.N
        self.possible_agents = [f"robot_{i}" for i in range(N)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        obs_high = self.sim.observation_high().numpy()
        self._obs_space = gymnasium.spaces.Box(np.zeros_like(obs_high), obs_high, dtype=np.float32)
        if self.dict_observations:
            # the layout of PettingZoo's own masked envs (the classic games)
            self._obs_space = gymnasium.spaces.Dict({
                "observation": self._obs_space,
                "action_mask": gymnasium.spaces.Box(0, 1, shape=(2,), dtype=np.int8)})
        self._act_space = gymnasium.spaces.Discrete(2)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}
        state_high = np.concatenate([np.tile(obs_high, N), np.ones(4, dtype=np.float32)])
        self.state_space = gymnasium.spaces.Box(
            np.zeros_like(state_high), state_high, dtype=np.float32
        )
        self._generator = torch.Generator(device=self.sim.device)
        self._generator.seed()
        self._state = None
        self._obs = None
        self._global = None
        self._switch = torch.zeros((1, N), dtype=torch.bool, device=self.sim.device)
        self._done = False
        self._window = None

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Discrete:
        self._check_agent(agent)
        return self._act_space

    @torch.inference_mode()
    def reset(self, seed: int | None = None, options: dict | None = None):
        seed = check_seed(seed)  # before anything changes
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        if options:
            # PettingZoo's API test passes an arbitrary key, so unknown keys warn, not raise
            gymnasium.logger.warn(f"reset options {sorted(map(str, options))} are not read: "
                                  "configure the env with its keywords (see the env card)")
        if seed is not None:
            self._generator.manual_seed(seed)
        self._state = self.sim.init(1, self._generator)
        self._done = False
        self.agents = self.possible_agents[:]
        self._refresh()
        return self._obs_dict(), self._infos()

    @torch.inference_mode()
    def step(self, actions: dict[str, Any]):
        if self._state is None:
            raise ValueError("step() called before reset()")
        if self._done:
            raise ValueError("step() called after the episode ended (truncated, or every robot "
                             "failed): call reset()")
        switch = self._parse_actions(actions)
        self._switch.copy_(torch.from_numpy(switch).unsqueeze(0))
        result = self.sim.step(self._state, self._switch, self._generator, validate=False)
        self._refresh(result.code)
        truncated = bool(result.truncated[0])
        if self.config.fails:
            return self._step_with_failures(result, truncated)
        rewards = dict(zip(self.agents, result.reward[0].tolist()))
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, truncated)
        obs, infos = self._obs_dict(), self._infos()
        if truncated:
            self._done = True
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _step_with_failures(self, result, truncated: bool):
        """The end of a step when robots can fail: the robots that failed in it are
        terminated, and leave ``agents`` (PettingZoo's convention for agents that die)."""
        live = self.agents
        failed = self._state.failed[0].tolist()
        reward = result.reward[0].tolist()
        rewards = {a: reward[self._index[a]] for a in live}
        terminations = {a: failed[self._index[a]] for a in live}
        truncations = dict.fromkeys(live, truncated)
        obs, infos = self._obs_dict(live), self._infos(live)
        self.agents = [] if truncated else [a for a in live if not terminations[a]]
        self._done = not self.agents
        return obs, rewards, terminations, truncations, infos

    @torch.inference_mode()
    def state(self) -> np.ndarray:
        if self._state is None:
            raise ValueError("state() called before reset()")
        if self._global is None:  # built on demand: most loops never ask for it
            self._global = self.sim.global_state(self._state, *self._obs_code)[0].numpy(force=True)
        return self._global.copy()  # the caller's own: writing into it changes nothing here

    @torch.inference_mode()
    def render(self) -> str | np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; nothing to render")
            return None
        if self._state is None:
            raise ValueError("render() called before reset()")
        if self.render_mode == "ansi":
            return self._ansi()
        image = self._frame()
        if self.render_mode == "rgb_array":
            return image
        if self._window is None:
            self._window = render.Window(self.metadata["render_fps"])
        self._window.show(image)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None

    # --- helpers -----------------------------------------------------------------------------
    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are robot_0 ... robot_{len(self._index) - 1}")

    def _parse_actions(self, actions: dict[str, Any]) -> np.ndarray:
        """Validate every action before anything changes; returns N bools (switch)."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> 0 or 1, got {type(actions).__name__}")
        unknown = actions.keys() - self._index.keys()
        if unknown:
            raise ValueError(f"unknown agent(s) {sorted(map(str, unknown))} in actions")
        try:
            values = [actions[a] for a in self.agents]
        except KeyError as missing:
            raise ValueError(f"no action for live agent {missing.args[0]!r}") from None
        if all(v.__class__ in _PLAIN_INTS and (v == 0 or v == 1) for v in values):
            switch = np.array(values, dtype=bool)  # the common case, checked cheaply
        else:
            switch = np.array([_action_value(a, v) for a, v in zip(self.agents, values)], dtype=bool)
        if len(self.agents) < len(self.possible_agents):  # some have failed: they keep
            full = np.zeros(len(self.possible_agents), dtype=bool)
            full[[self._index[a] for a in self.agents]] = switch
            switch = full
        return switch

    def _refresh(self, code: torch.Tensor | None = None) -> None:
        if code is None:
            code = self.sim.agent_state(self._state)
        obs = self.sim.observe(self._state, code)
        self._obs = obs[0].numpy(force=True)
        self._obs_code = (obs, code)
        self._global = None
        self._code = code[0].tolist()
        self._prod = self.sim.productivity(self._state)[0].tolist()

    def _obs_dict(self, agents: list[str] | None = None) -> dict[str, Any]:
        # rows of a copy: the caller may normalise them in place without touching the env
        rows = self._obs.copy()
        if not self.dict_observations:
            out = dict(zip(self.possible_agents, rows))
        else:
            masks = self.sim.action_mask(self._state)[0].numpy(force=True)  # a fresh int8 array
            out = {a: {"observation": row, "action_mask": mask}
                   for a, row, mask in zip(self.possible_agents, rows, masks)}
        return out if agents is None else {a: out[a] for a in agents}

    def _infos(self, agents: list[str] | None = None) -> dict[str, dict[str, Any]]:
        # plain Python values only, so that loggers can write them as JSON
        gamma = self._obs[:, 0].tolist()
        out = {
            a: {"state": code, "gamma": g, "productivity": p}
            for a, code, g, p in zip(self.possible_agents, self._code, gamma, self._prod)
        }
        if self.config.fails:
            for a, failed in zip(self.possible_agents, self._state.failed[0].tolist()):
                out[a]["failed"] = failed
        return out if agents is None else {a: out[a] for a in agents}

    def _failed(self) -> list[bool] | None:
        """Which robots have failed, or None where the config has no failures."""
        return self._state.failed[0].tolist() if self.config.fails else None

    def _frame(self) -> np.ndarray:
        t = int(self._state.t[0]) * self.config.dt
        if self.config.interactions != "spatial":
            return render.frame(self.config, self._code, t, failed=self._failed())
        positions = self.sim.positions(self._state)[0].numpy(force=True)
        visible = self.sim.visible(self._state)[0].numpy(force=True)
        return render.frame(self.config, self._code, t, positions, visible, self._failed())

    def _ansi(self) -> str:
        t = int(self._state.t[0]) * self.config.dt
        failed = self._failed() or [False] * self.config.N
        chars = "".join(_FAILED_CHAR if f else _STATE_CHARS[AgentState(c)]
                        for c, f in zip(self._code, failed))
        counts = [self._code.count(s) for s in AgentState]
        frac = render.working_fraction(self._code, failed)
        line = (
            f"t={t:8.2f}s  {chars}  NL={counts[0]:3d} L={counts[1]:3d} "
            f"PLd={counts[2]:3d} PL={counts[3]:3d}  Pi/N={frac:.3f}"
        )
        if self.config.fails:  # the counts are of the states the failed robots keep
            line += f"  failed={sum(failed):3d}"
        return line


_PLAIN_INTS = frozenset({int, np.int64, np.int32, np.int16, np.int8, np.uint8})


def _action_value(agent: str, action: Any) -> bool:
    if action.__class__ in _PLAIN_INTS and (action == 0 or action == 1):
        return action == 1  # the common case, without the general checks below
    if isinstance(action, np.ndarray) and action.shape == () and np.issubdtype(action.dtype, np.integer):
        action = action.item()
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, Integral):
        raise ValueError(
            f"action for {agent!r} is {action!r} ({type(action).__name__}): must be the int 0 "
            "(keep) or 1 (switch)"
        )
    if action not in (0, 1):
        raise ValueError(f"action for {agent!r} is {action!r}: must be 0 (keep) or 1 (switch)")
    return bool(action)


def parallel_env(**kwargs: Any) -> SacrificeParallelEnv:
    """The parallel env; keywords as :class:`SacrificeParallelEnv`."""
    return SacrificeParallelEnv(**kwargs)


def raw_env(**kwargs: Any):
    """The AEC env, through PettingZoo's own conversion of the parallel env."""
    return parallel_to_aec(parallel_env(**kwargs))


class ActionCheck(wrappers.BaseWrapper):
    """Checks each action of the AEC env when its agent takes it, before anything changes:
    a live agent's must be 0 or 1, a done agent's None (PettingZoo's convention). It raises
    ValueError naming the agent, which ``python -O`` keeps (PettingZoo's
    ``AssertOutOfBoundsWrapper`` asserts, and ``parallel_to_aec`` drops the done agent's
    pending action before its own assert); after the error the env is unchanged and
    usable."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            if action is not None:
                raise ValueError(f"{agent!r} is done: PettingZoo steps a done agent with "
                                 f"None, got {action!r}")
        else:
            _action_value(agent, action)
        super().step(action)


def env(**kwargs: Any):
    """The AEC env: PettingZoo's conversion of the parallel env, each action checked when
    given (:class:`ActionCheck`) and PettingZoo's call-order wrapper."""
    return wrappers.OrderEnforcingWrapper(ActionCheck(raw_env(**kwargs)))
