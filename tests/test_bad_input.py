"""Bad input raises ValueError naming what is wrong, before anything changes."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from conftest import assert_same_state, snapshot
from sacrifice_env import make_config
from sacrifice_env.sacrifice_v0 import parallel_env


@pytest.fixture
def stepped_env():
    """An env some steps into an episode, so that a change of state would show."""
    env = parallel_env(preset="meanfield", N=4, T=20.0, initial_pl=1)
    env.reset(seed=0)
    for _ in range(10):
        env.step({a: int(i == 0) for i, a in enumerate(env.agents)})
    return env


def _frozen(env):
    """Everything a failed step must leave alone: the core state, the generator, state()."""
    return snapshot(env._state), env._generator.get_state().clone(), env.state().copy()


def _assert_unchanged(env, before):
    core, gen, global_state = before
    assert_same_state(snapshot(env._state), core, "core state after a rejected step")
    assert np.array_equal(env._generator.get_state().numpy(), gen.numpy())
    np.testing.assert_array_equal(env.state(), global_state)


@pytest.mark.parametrize("action", [2, -1, 0.5, float("nan"), "1", None, True, 1.0, [1]])
def test_bad_action_names_the_agent_and_changes_nothing(stepped_env, action):
    env = stepped_env
    actions = dict.fromkeys(env.agents, 0)
    actions["robot_2"] = action
    before = _frozen(env)
    with pytest.raises(ValueError, match="robot_2"):
        env.step(actions)
    _assert_unchanged(env, before)
    env.step(dict.fromkeys(env.agents, 0))  # and the env still works


@pytest.mark.parametrize("action", [0, 1, np.int64(1), np.int8(0), np.array(1)])
def test_integer_like_actions_are_accepted(stepped_env, action):
    actions = dict.fromkeys(stepped_env.agents, 0)
    actions["robot_1"] = action
    stepped_env.step(actions)


def test_unknown_agent_is_named_and_changes_nothing(stepped_env):
    env = stepped_env
    actions = dict.fromkeys(env.agents, 0)
    actions["robot_9"] = 0
    before = _frozen(env)
    with pytest.raises(ValueError, match="robot_9"):
        env.step(actions)
    _assert_unchanged(env, before)


def test_missing_live_agent_is_named_and_changes_nothing(stepped_env):
    env = stepped_env
    actions = dict.fromkeys(env.agents, 0)
    del actions["robot_3"]
    before = _frozen(env)
    with pytest.raises(ValueError, match="robot_3"):
        env.step(actions)
    _assert_unchanged(env, before)


def test_actions_not_a_dict(stepped_env):
    before = _frozen(stepped_env)
    with pytest.raises(ValueError, match="dict"):
        stepped_env.step([0, 0, 0, 0])
    _assert_unchanged(stepped_env, before)


def test_step_before_reset():
    env = parallel_env(N=2, T=2.0)
    with pytest.raises(ValueError, match="reset"):
        env.step({"robot_0": 0, "robot_1": 0})
    with pytest.raises(ValueError, match="reset"):
        env.state()


def test_step_after_truncation():
    env = parallel_env(preset="meanfield", N=2, T=1.0)
    env.reset(seed=0)
    while env.agents:
        env.step(dict.fromkeys(env.agents, 0))
    before = _frozen(env)
    with pytest.raises(ValueError, match="truncat"):
        env.step({"robot_0": 0, "robot_1": 0})
    with pytest.raises(ValueError, match="truncat"):
        env.step({})
    _assert_unchanged(env, before)
    env.reset(seed=1)  # a reset starts a new episode
    env.step(dict.fromkeys(env.agents, 0))


def test_unknown_agent_in_space_queries():
    env = parallel_env(N=2, T=2.0)
    with pytest.raises(ValueError, match="robot_2"):
        env.observation_space("robot_2")
    with pytest.raises(ValueError, match="robot_2"):
        env.action_space("robot_2")


N = 4
BAD_FIELDS = [
    ("N", 1), ("N", 2.5), ("N", "3"), ("N", True),
    ("dt", 0), ("dt", -1), ("dt", float("nan")), ("dt", float("inf")), ("dt", "0.1"),
    ("T", 0), ("T", 2.01), ("T", -2.0), ("T", None),
    ("gamma_thresh", 0), ("gamma_thresh", 1), ("gamma_thresh", 1.5),
    ("dp0", 0), ("dp0", -1.0), ("dp0", [1.0, 1.0]), ("dp0", [1.0, 1.0, -1.0, 1.0]),
    ("dp0", [1.0, float("nan"), 1.0, 1.0]), ("dp0", "1.0"),
    ("loss", "foo"), ("loss", None),
    ("r_L", 0), ("r_L", float("inf")), ("r_L", -0.1),
    ("interactions", "foo"),
    ("r_int", -1), ("r_int", float("nan")),
    ("collaboration", "x"),
    ("tau_p", 0), ("tau_p", -3.0),
    ("pl_dagger", "x"),
    ("tau_window", 0), ("tau_window", -1.0),
    ("initial_pl", -1), ("initial_pl", N + 1), ("initial_pl", [0, 0]), ("initial_pl", [N]),
    ("initial_pl", [-1]), ("initial_pl", 1.5),
    ("reward", "x"),
    ("tau_L", 0), ("tau_L", float("inf")),
    ("tau_int", 0), ("tau_int", -2.0),
]


def _field_message(field):
    # the message starts with the field's name (dp0[i] / "initial_pl index" for one entry)
    return rf"^{re.escape(field)}\b"


@pytest.mark.parametrize("field, value", BAD_FIELDS, ids=[f"{f}={v!r}" for f, v in BAD_FIELDS])
def test_bad_config_field_is_named(field, value):
    kw = dict(N=N, dt=0.02, T=2.0)
    kw[field] = value
    with pytest.raises(ValueError, match=_field_message(field)):
        make_config("paper_abm", **kw)
    with pytest.raises(ValueError, match=_field_message(field)):
        parallel_env(preset="paper_abm", **kw)


@pytest.mark.parametrize("field, bad", [("r_int", -1.0), ("tau_p", 0.0), ("N", 1)])
def test_bad_value_message_gives_value_and_range(field, bad):
    with pytest.raises(ValueError) as info:
        make_config("paper_abm", **{field: bad})
    message = str(info.value)
    assert f"{field}={bad!r}" in message and ("must be" in message or "range" in message)


@pytest.mark.parametrize("pair", [("tau_L", "r_L"), ("tau_int", "r_int")])
def test_time_and_rate_both_given(pair):
    time_name, rate_name = pair
    with pytest.raises(ValueError, match=rf"{time_name}.*{rate_name}|{rate_name}.*{time_name}"):
        make_config("paper_abm", **{time_name: 2.0, rate_name: 0.5})


def test_unknown_config_keyword_lists_valid_fields():
    with pytest.raises(ValueError, match="tau_pp") as info:
        make_config("paper_abm", tau_pp=3.0)
    for field in ("N", "dt", "tau_p", "r_int", "tau_L", "initial_pl", "reward"):
        assert repr(field) in str(info.value) or field in str(info.value)
    with pytest.raises(ValueError, match="tau_pp"):
        parallel_env(tau_pp=3.0)


def test_unknown_preset_lists_valid_presets():
    with pytest.raises(ValueError, match="nope") as info:
        make_config("nope")
    assert "meanfield" in str(info.value) and "paper_abm" in str(info.value)
    with pytest.raises(ValueError, match="meanfield"):
        parallel_env(preset="nope")


def test_unknown_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="rgb")


def test_config_is_frozen():
    cfg = make_config("paper_abm")
    with pytest.raises(Exception):
        cfg.N = 3  # type: ignore[misc]


def test_replace_validates_too():
    cfg = make_config("paper_abm")
    with pytest.raises(ValueError, match=r"^dt\b"):
        cfg.replace(dt=-1.0)
    assert cfg.replace(N=5).N == 5 and math.isclose(cfg.replace(tau_L=2.0).r_L, 0.5)


# --- seeds, reset options and the arrays the env hands out (issue #12) ---------------------
@pytest.mark.parametrize("seed", [1.5, float("nan"), -1, "5", True, np.bool_(True), 2**64,
                                  [1], np.float64(2.0)])
def test_a_bad_seed_is_refused_before_anything_changes(stepped_env, seed):
    before = _frozen(stepped_env)
    with pytest.raises(ValueError, match="seed="):
        stepped_env.reset(seed=seed)
    _assert_unchanged(stepped_env, before)


@pytest.mark.parametrize("seed", [0, 7, np.int64(7), np.uint64(2**64 - 1), 2**64 - 1, None])
def test_good_seeds_are_taken_and_numpy_ints_act_as_python_ints(seed):
    env = parallel_env(preset="meanfield", N=4, T=2.0)
    obs, _ = env.reset(seed=seed)
    if seed is not None:
        again = parallel_env(preset="meanfield", N=4, T=2.0)
        again.reset(seed=int(seed))
        for _ in range(8):
            a = env.step(dict.fromkeys(env.agents, 0))[0]
            b = again.step(dict.fromkeys(again.agents, 0))[0]
            assert all(np.array_equal(a[k], b[k]) for k in a)


def test_reset_options_warn_when_given_and_must_be_a_dict():
    env = parallel_env(preset="meanfield", N=4, T=2.0)
    with pytest.warns(UserWarning, match=r"\['initial_pl'\] are not read"):
        env.reset(seed=0, options={"initial_pl": 2})
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options=["initial_pl"])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0, options={})  # empty: nothing to warn about
        env.reset(seed=0)


def test_writing_into_what_the_env_returns_changes_nothing_in_the_env():
    env = parallel_env(preset="meanfield", N=4, T=5.0, initial_pl=1)
    obs, _ = env.reset(seed=0)
    state = env.state()
    kept_state = state.copy()
    for a in obs:
        obs[a][:] = -99.0  # an in-place normalisation gone wrong
    state[:] = 42.0
    np.testing.assert_array_equal(env.state(), kept_state)
    reference = parallel_env(preset="meanfield", N=4, T=5.0, initial_pl=1)
    reference.reset(seed=0)
    for _ in range(10):
        got = env.step(dict.fromkeys(env.agents, 0))[0]
        want = reference.step(dict.fromkeys(reference.agents, 0))[0]
        for a in got:
            np.testing.assert_array_equal(got[a], want[a])
            got[a] *= 0.0
        np.testing.assert_array_equal(env.state(), reference.state())


# --- the core's switch tensor and the TorchRL env's actions (issue #12) --------------------
def _core(B=3, N=4):
    import torch

    from sacrifice_env.core import Simulator

    sim = Simulator(make_config("meanfield", N=N, T=5.0))
    gen = torch.Generator().manual_seed(0)
    state = sim.init(B, gen)
    for _ in range(4):
        sim.step(state, torch.zeros(B, N, dtype=torch.bool), gen)
    return sim, state, gen


def _bad_switches():
    import torch

    return {
        "all-zero wrong shape": torch.zeros(3, 5, dtype=torch.bool),
        "broadcasting row": torch.ones(1, 4, dtype=torch.bool),
        "flat": torch.zeros(12, dtype=torch.bool),
        "half": torch.full((3, 4), 0.5),
        "nan": torch.full((3, 4), float("nan")),
        "two": torch.full((3, 4), 2),
        "minus one": torch.full((3, 4), -1),
        "numpy": np.zeros((3, 4), dtype=bool),
        "list": [[0] * 4] * 3,
        "none": None,
    }


@pytest.mark.parametrize("name", list(_bad_switches()))
def test_a_bad_switch_tensor_is_refused_before_the_generator_or_state_moves(name):
    sim, state, gen = _core()
    before, gen_before = snapshot(state), gen.get_state().clone()
    with pytest.raises(ValueError, match="switch"):
        sim.step(state, _bad_switches()[name], gen)
    assert_same_state(snapshot(state), before, f"core state after switch {name}")
    assert np.array_equal(gen.get_state().numpy(), gen_before.numpy())


def test_switch_as_zero_one_numbers_acts_as_bool():
    import torch

    sim_a, a, gen_a = _core()
    sim_b, b, gen_b = _core()
    flips = torch.tensor([[1, 0, 0, 1], [0, 0, 0, 0], [0, 1, 1, 0]])
    for _ in range(5):
        ra = sim_a.step(a, flips, gen_a)
        rb = sim_b.step(b, flips.bool(), gen_b)
        assert torch.equal(ra.code, rb.code)


def test_simulator_needs_a_config_and_takes_numpy_batch_sizes():
    from sacrifice_env.core import Simulator

    with pytest.raises(ValueError, match="SwarmConfig"):
        Simulator({"N": 4})
    sim = Simulator(make_config("meanfield", N=4))
    assert sim.init(np.int64(2), None).t.shape == (2,)
    with pytest.raises(ValueError, match="B="):
        sim.init(np.float64(2.0), None)


def test_the_torchrl_env_refuses_bad_actions_and_stepping_before_reset():
    import torch

    from sacrifice_env.torchrl_env import SacrificeEnv

    env = SacrificeEnv(batch_size=2, config=make_config("meanfield", N=4, T=5.0))
    td = env.rand_action()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(td)
    td = env.reset()
    td["agents", "action"] = torch.full((2, 4), 2)
    before = snapshot(env._swarms)
    with pytest.raises(ValueError, match="0 \\(keep\\) and 1 \\(switch\\)"):
        env.step(td)
    assert_same_state(snapshot(env._swarms), before, "TorchRL env after a bad action")
    with pytest.raises(ValueError, match="seed="):
        env.set_seed(-1)


# --- the AEC env (issue #12) -----------------------------------------------------------------
@pytest.mark.parametrize("action", [2, -1, 0.5, "1", None, True, [1]])
def test_aec_bad_action_names_the_agent_that_got_it_and_the_env_goes_on(action):
    from sacrifice_env.sacrifice_v0 import env as aec_env

    e = aec_env(preset="meanfield", N=3, T=1.0)
    e.reset(seed=0)
    e.step(0)  # robot_0 acts, robot_1 is next
    with pytest.raises(ValueError, match="robot_1"):
        e.step(action)
    assert e.agent_selection == "robot_1"
    for _ in range(6):  # the env is still usable: whole cycles of good actions
        e.step(0)
    assert e.agent_selection == "robot_1"


def test_aec_done_agent_stepped_with_an_action_is_refused_and_none_still_works():
    from sacrifice_env.sacrifice_v0 import env as aec_env

    e = aec_env(preset="meanfield", N=2, T=0.5)  # two steps of 0.25 s
    e.reset(seed=0)
    while not any(e.truncations.values()):
        e.step(0)
    with pytest.raises(ValueError, match="is done"):
        e.step(0)
    while e.agents:
        e.step(None)
    assert e.agents == []


def test_aec_action_check_survives_python_dash_O():
    import subprocess
    import sys

    code = ("from sacrifice_env.sacrifice_v0 import env\n"
            "e = env(preset='meanfield', N=2, T=1.0); e.reset(seed=0)\n"
            "try:\n    e.step(5)\nexcept ValueError as err:\n    print('refused:', err)\n")
    done = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert "refused:" in done.stdout and "robot_0" in done.stdout, done.stderr


# --- extreme but accepted configs, memory bounds (issue #12) ---------------------------------
EDGES = [("dp0", 1e-6), ("dp0", 1e6), ("tau_p", 1e-6), ("tau_p", 1e12),
         ("gamma_thresh", 1e-6), ("gamma_thresh", 1 - 1e-6), ("r_L", 1e-9), ("r_L", 1e3),
         ("r_int", 0.0), ("r_int", 1e3), ("tau_window", 1e6)]


@pytest.mark.parametrize("preset", ["meanfield", "paper_abm"])
@pytest.mark.parametrize("field, value", EDGES, ids=[f"{f}={v:g}" for f, v in EDGES])
def test_accepted_edge_configs_stay_finite_everywhere(preset, field, value):
    env = parallel_env(preset=preset, N=5, T=2.0, initial_pl=1, **{field: value})
    obs, infos = env.reset(seed=0)
    for k in range(30):
        if not env.agents:
            break
        obs, rewards, _, _, infos = env.step({a: int((k + i) % 3 == 0)
                                              for i, a in enumerate(env.agents)})
        assert np.isfinite(np.stack(list(obs.values()))).all()
        assert np.isfinite(env.state()).all()
        assert all(math.isfinite(r) for r in rewards.values())
        assert all(math.isfinite(i["gamma"]) and math.isfinite(i["productivity"])
                   for i in infos.values())


@pytest.mark.parametrize("field, value", [("dp0", 1e-40), ("dp0", 1e39), ("tau_p", 1e-300),
                                          ("tau_p", 1e30), ("gamma_thresh", 1e-300),
                                          ("dp0", [1.0, 1.0, 1e-9])])
def test_values_beyond_what_float32_holds_are_refused_with_the_range(field, value):
    with pytest.raises(ValueError, match=rf"{field}(\[\d\])?=.* out of range: must be a finite float in \["):
        make_config("paper_abm", N=3, **{field: value})


def test_a_config_too_large_for_one_swarm_names_its_size_and_the_fields():
    for kw in ({"N": 2**40}, {"N": 1_000_000, "tau_window": 200.0, "T": 400.0}):
        with pytest.raises(ValueError, match=r"GiB for one swarm .* lower N, tau_window"):
            make_config("meanfield", **kw)
    # a window longer than the episode is capped at it: no memory for steps never reached
    cfg = make_config("paper_abm", tau_window=1e6)
    assert cfg.window_steps == cfg.n_steps


def test_a_window_longer_than_the_episode_observes_as_the_uncapped_one():
    # the rates count every interaction since t = 0 over the time elapsed either way
    long_env = parallel_env(preset="meanfield", N=4, T=20.0, tau_window=1e5, initial_pl=1)
    episode_env = parallel_env(preset="meanfield", N=4, T=20.0, tau_window=20.0, initial_pl=1)
    a, _ = long_env.reset(seed=3)
    b, _ = episode_env.reset(seed=3)
    while long_env.agents:
        a = long_env.step(dict.fromkeys(long_env.agents, 0))[0]
        b = episode_env.step(dict.fromkeys(episode_env.agents, 0))[0]
        for agent in a:
            np.testing.assert_array_equal(a[agent], b[agent])


def test_a_batch_beyond_the_memory_available_is_refused_before_allocating(monkeypatch):
    from sacrifice_env import memory
    from sacrifice_env.core import Simulator

    sim = Simulator(make_config("meanfield", N=30))
    monkeypatch.setattr(memory, "available_bytes", lambda: 10 * 2**20)  # 10 MiB left
    with pytest.raises(MemoryError, match=r"a batch of 4096 swarms needs about .* GiB"):
        sim.init(4096)
    assert sim.init(2).t.shape == (2,)


def test_large_well_mixed_swarms_draw_pairs_without_n_squared_tables():
    import torch

    from sacrifice_env.core import Simulator

    N = 50_000  # the N x N pair tables this replaced would take 40 GB
    sim = Simulator(make_config("meanfield", N=N, T=1.0, tau_window=1.0, r_int=4000.0,
                                initial_pl=N // 2))
    gen = torch.Generator().manual_seed(0)
    state = sim.init(1, gen)
    a, b, valid = sim.interaction_model.draw(state, gen)
    assert valid.sum() > 0 and bool((a != b).all())
    assert int(a.min()) >= 0 and int(max(a.max(), b.max())) < N


def test_pairs_are_uniform_over_ordered_pairs_of_distinct_robots():
    import torch

    from sacrifice_env.core import Simulator

    N = 5
    sim = Simulator(make_config("meanfield", N=N, T=1.0, r_int=2000.0))
    gen = torch.Generator().manual_seed(0)
    state = sim.init(64, gen)
    a, b, valid = sim.interaction_model.draw(state, gen)
    a, b = a[valid], b[valid]
    assert bool((a != b).all())
    counts = torch.bincount(a * N + b, minlength=N * N).view(N, N).double()
    assert bool((counts.diagonal() == 0).all())
    expected = valid.sum().item() / (N * (N - 1))
    off = counts[~torch.eye(N, dtype=torch.bool)]
    chi2 = float(((off - expected) ** 2 / expected).sum())
    assert chi2 < 19 + 5 * (2 * 19) ** 0.5  # 19 degrees of freedom, about 5 sigma


def test_make_config_with_a_preset_that_is_not_a_string():
    with pytest.raises(ValueError, match=r"preset=\['paper_abm'\] unknown"):
        make_config(["paper_abm"])


def test_complex_trajectories_are_refused():
    from sacrifice_env import trajectories as tr

    d = tr.builtin("cylinder10")
    with pytest.raises(ValueError, match="truth: complex values"):
        tr.TrajectoryData(time=d.time, truth=d.truth.astype(complex),
                          dead_reckoned=d.dead_reckoned, radius=d.radius, height=d.height)
