"""Shared helpers: small configs, hand-built draws, state snapshots, episode recording.

The core's state and draws are plain dataclasses of tensors, so the transition tests build
them by hand; the helpers here keep that readable (one event list per step, one robot's
fields at a time).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import pytest
import torch

from sacrifice_env import AgentState, Draws, Simulator, SwarmState, make_config
from sacrifice_env.core import DR, PL, PL_DAGGER

MODES = {"DR": DR, "PL_dagger": PL_DAGGER, "PL": PL}


@pytest.fixture
def small_config():
    """A factory of quick configs: the paper_abm preset cut to a few robots and seconds."""

    def make(preset: str | None = "paper_abm", **overrides):
        fields = dict(N=4, T=2.0)
        fields.update(overrides)
        return make_config(preset, **fields)

    return make


# --- hand-built draws and states ------------------------------------------------------------
def hand_draws(
    sim: Simulator,
    events: Sequence[tuple[int, int]] | Sequence[Sequence[tuple[int, int]]] = (),
    B: int = 1,
    loss_u: float = 1.0,
    pd_steps: int | torch.Tensor | None = None,
) -> Draws:
    """The draws of one step with exactly the interaction events given.

    ``events`` is one list of (a, b) pairs for every swarm, or one list per swarm (padded
    with invalid events to a common length, as the core's own draws are). ``loss_u`` is the
    uniform draw of the Poisson loss model for every robot: 1.0 means nobody gets lost,
    0.0 means every not-lost DR does. ``pd_steps`` is the PL_dagger length given to robots
    that switch now (default: the config's deterministic length).
    """
    cfg = sim.cfg
    per_swarm = _per_swarm_events(events, B)
    M = max((len(e) for e in per_swarm), default=0)
    ev_a = torch.zeros((B, M), dtype=torch.int64)
    ev_b = torch.ones((B, M), dtype=torch.int64)
    ev_valid = torch.zeros((B, M), dtype=torch.bool)
    for s, evs in enumerate(per_swarm):
        for m, (a, b) in enumerate(evs):
            ev_a[s, m], ev_b[s, m], ev_valid[s, m] = a, b, True
    loss = None if cfg.loss == "deterministic" else torch.full((B, cfg.N), float(loss_u))
    # the same dtype as the core's own draws, so hand-built steps keep the state's dtypes
    dtype = sim.draw(sim.init(1), torch.Generator().manual_seed(0)).pd_steps.dtype
    if pd_steps is None:
        pd_steps = cfg.tau_p_steps
    if not isinstance(pd_steps, torch.Tensor):
        pd_steps = torch.full((B, cfg.N), int(pd_steps))
    pd_steps = pd_steps.to(dtype)
    return Draws(loss=loss, pd_steps=pd_steps, ev_a=ev_a, ev_b=ev_b, ev_valid=ev_valid)


def _per_swarm_events(events, B):
    if len(events) and not isinstance(events[0][0], (int, np.integer)):
        assert len(events) == B, "give one event list per swarm"
        return [list(e) for e in events]
    return [list(events) for _ in range(B)]


def set_robot(
    sim: Simulator,
    state: SwarmState,
    i: int,
    mode: str = "DR",
    *,
    swarm: int = 0,
    age: int | None = None,
    err: float | None = None,
    lost: bool | None = None,
    pd_needed: int | None = None,
    pd_elapsed: int = 0,
) -> None:
    """Put robot ``i`` of one swarm in a chosen condition, in place.

    ``lost=True`` / ``False`` sets the error just above / at half the threshold (Poisson-loss
    style); under deterministic loss pass ``age`` instead, and the error follows from it."""
    state.mode[swarm, i] = MODES[mode]
    thr = float(sim.const.err_thresh[i])
    if age is not None:
        state.age[swarm, i] = age
        if sim.cfg.loss == "deterministic" and err is None:
            err = thr * age / sim.cfg.tau_L_steps
    if lost is not None:
        err = 2.0 * thr if lost else 0.5 * thr
    if err is not None:
        state.err[swarm, i] = err
    if mode == "PL":
        state.err[swarm, i] = 0.0
    if mode == "PL_dagger":
        state.pd_needed[swarm, i] = 10**6 if pd_needed is None else pd_needed
        state.pd_elapsed[swarm, i] = pd_elapsed


def codes(sim: Simulator, state: SwarmState, swarm: int = 0) -> list[AgentState]:
    return [AgentState(int(c)) for c in sim.agent_state(state)[swarm]]


def no_switch(sim: Simulator, B: int = 1) -> torch.Tensor:
    return torch.zeros((B, sim.cfg.N), dtype=torch.bool)


def switch_of(sim: Simulator, robots: Sequence[int], B: int = 1) -> torch.Tensor:
    s = no_switch(sim, B)
    s[:, list(robots)] = True
    return s


def robot_obs(fields, columns, rows) -> torch.Tensor:
    """(1, n, len(fields)) observations, one robot per row: (state, *values), state one of
    "dr", "lost", "pd", "pl" and values those of the named ``columns``; the rest 0."""
    obs = torch.zeros((1, len(rows), len(fields)))
    for i, (state, *values) in enumerate(rows):
        obs[0, i, fields.index("lost")] = float(state == "lost")
        obs[0, i, fields.index("mode_DR")] = float(state in ("lost", "dr"))
        obs[0, i, fields.index("mode_PL")] = float(state == "pl")
        obs[0, i, fields.index("mode_PL_dagger")] = float(state == "pd")
        for name, value in zip(columns, values, strict=True):
            obs[0, i, fields.index(name)] = value
    return obs


def regime_obs(rows, N: int = 30) -> torch.Tensor:
    """Observations of a ``meanfield`` config of N robots with both options beyond the
    paper's columns: rows of (state, rate_effective, rate_corrective, rate_all_memory)."""
    fields = make_config("meanfield", N=N, observe_corrective=True, tau_memory=100.0).obs_fields
    return robot_obs(fields, ("rate_effective", "rate_corrective", "rate_all_memory"), rows)


# --- snapshots and comparisons --------------------------------------------------------------
def snapshot(state: SwarmState) -> dict[str, torch.Tensor]:
    """A deep copy of every field of a core state."""
    return {f.name: getattr(state, f.name).clone() for f in dataclasses.fields(state)}


def assert_same_state(a: SwarmState | dict, b: SwarmState | dict, where: str = "") -> None:
    """Every field identical (values, dtype and shape)."""
    da = a if isinstance(a, dict) else snapshot(a)
    db = b if isinstance(b, dict) else snapshot(b)
    assert da.keys() == db.keys()
    for name in da:
        x, y = da[name], db[name]
        assert x.dtype == y.dtype and x.shape == y.shape, f"{where}: field {name} differs in kind"
        assert torch.equal(x, y), f"{where}: field {name} differs"


# --- recording PettingZoo episodes ----------------------------------------------------------
Policy = Callable[[int, dict, dict], dict]


def random_policy(seed: int, p_switch: float = 0.1) -> Policy:
    """Switch each live agent with probability ``p_switch``, from its own numpy generator."""
    rng = np.random.default_rng(seed)

    def act(t, obs, infos):
        return {a: int(rng.random() < p_switch) for a in obs}

    return act


def record_episode(env, seed: int | None, policy: Policy, between_steps: Callable | None = None):
    """Run one whole episode; returns the list of (obs, rewards, terms, truncs, infos, state)
    after reset (rewards etc. empty there) and after every step."""
    obs, infos = env.reset(seed=seed)
    frames = [(obs, {}, {}, {}, infos, env.state().copy())]
    t = 0
    while env.agents:
        actions = policy(t, {a: obs[a] for a in env.agents}, infos)
        obs, rew, term, trunc, infos = env.step(actions)
        frames.append((obs, rew, term, trunc, infos, env.state().copy()))
        t += 1
        if between_steps is not None:
            between_steps(t)
    return frames


def assert_same_frames(fa, fb) -> None:
    assert len(fa) == len(fb), "episodes of different length"
    for t, (x, y) in enumerate(zip(fa, fb)):
        for k, (u, v) in enumerate(zip(x, y)):
            _assert_equal_tree(u, v, f"step {t}, item {k}")


def frames_equal(fa, fb) -> bool:
    try:
        assert_same_frames(fa, fb)
    except AssertionError:
        return False
    return True


def _assert_equal_tree(u, v, where):
    if isinstance(u, dict):
        assert isinstance(v, dict) and u.keys() == v.keys(), where
        for key in u:
            _assert_equal_tree(u[key], v[key], f"{where}/{key}")
    elif isinstance(u, np.ndarray):
        assert isinstance(v, np.ndarray) and u.dtype == v.dtype, where
        np.testing.assert_array_equal(u, v, err_msg=where)
    else:
        assert type(u) is type(v) and u == v, f"{where}: {u!r} != {v!r}"


def stub_feedback_search(monkeypatch, rule) -> None:
    """Make the experiments' feedback rule ``rule`` at every point, instead of searching
    for it (a search takes minutes): for tests of the steps that evaluate it."""
    from baselines.feedback import SearchResult
    from experiments import learned

    monkeypatch.setattr(learned, "feedback_policy",
                        lambda cfg, cache, **kw: SearchResult(rule, 0.0, 1))


def committed_policies(folder, *names: str):
    """``folder`` holding copies of the committed trained policies ``names``."""
    import shutil
    from pathlib import Path

    committed = Path(__file__).resolve().parents[1] / "results" / "policies"
    folder.mkdir()
    for name in names:
        shutil.copy(committed / name, folder)
    return folder
