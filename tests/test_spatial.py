"""The spatial model in the core: drift loss, spatial interactions, placements, presets."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test
from torchrl.envs.utils import check_env_specs

from baselines import AdaptiveSwitching, IndividualSwitching
from sacrifice_env import AgentState, Simulator, make_config, sacrifice_v0, trajectories
from sacrifice_env.core import DR
from sacrifice_env.evaluate import evaluate
from sacrifice_env.torchrl_env import SacrificeEnv

R, HEIGHT, DT, STEPS = 0.15, 0.6, 0.1, 20
A = 0.05  # m/s^2: robot 1's dead-reckoning offset grows as A t^2 along x


def two_robot_file(tmp_path, theta1=0.0):
    """Two robots standing still, 10 cm apart along the axis (robot 1 at angle theta1);
    robot 1's dead-reckoning offset is (A t^2, 0, 0), robot 0's zero."""
    t = np.arange(STEPS + 1) * DT
    truth = np.zeros((2, STEPS + 1, 3))
    truth[0, :, 0], truth[0, :, 2] = R, 0.2
    truth[1, :, 0], truth[1, :, 1], truth[1, :, 2] = R * math.cos(theta1), R * math.sin(theta1), 0.3
    dead = truth.copy()
    dead[1, :, 0] += A * t**2
    data = trajectories.TrajectoryData(time=t, truth=truth, dead_reckoned=dead, radius=R, height=HEIGHT)
    path = tmp_path / "two.npz"
    trajectories.save(data, path)
    return path, data


def two_robot_config(path, **kw):
    fields = dict(N=2, dt=DT, T=STEPS * DT, loss="drift", interactions="spatial",
                  collaboration="smart", tau_p=1.0, trajectories=str(path), placement="identity",
                  detection_rate=1e9, initial_pl=(0,))
    fields.update(kw)
    return make_config(None, **fields)


def run(cfg, steps, switch=None, seed=0):
    sim = Simulator(cfg)
    g = torch.Generator().manual_seed(seed)
    state = sim.init(1, g)
    errs = []
    for k in range(steps):
        s = torch.zeros((1, cfg.N), dtype=torch.bool) if switch is None else switch(k)
        sim.step(state, s, g)
        errs.append(float(state.err[0, 1]))
    return sim, state, errs


def test_drift_error_follows_the_dataset_and_a_correction_resets_it(tmp_path):
    path, data = two_robot_file(tmp_path)
    # they see each other (same angle, 10 cm apart), but communicate only at t = 1.0 s
    cfg = two_robot_config(path, comm_off=((0.0, 0.95), (1.05, math.inf)))
    _, _, errs = run(cfg, STEPS)
    off = data.offset[1, :, 0]
    for k, e in enumerate(errs, start=1):  # the error after step k, at sample k
        expected = off[k] - off[0] if k < 10 else off[k] - off[10]
        assert e == pytest.approx(abs(expected), abs=1e-6), k
    assert errs[9] == 0.0  # corrected at sample 10 exactly


def test_no_correction_while_communication_is_off(tmp_path):
    path, data = two_robot_file(tmp_path)
    cfg = two_robot_config(path, comm_off=((0.0, math.inf),))
    _, _, errs = run(cfg, STEPS)
    assert errs[-1] == pytest.approx(data.offset[1, STEPS, 0] - data.offset[1, 0, 0], rel=1e-6)


def test_hidden_robots_never_interact(tmp_path):
    path, _ = two_robot_file(tmp_path, theta1=math.pi)  # opposite sides of the cylinder
    cfg = two_robot_config(path)
    sim, state, errs = run(cfg, STEPS)
    assert int(state.window_sum.sum()) == 0
    assert not sim.visible(state).any()
    assert errs == sorted(errs) and errs[-1] > 0


def test_switching_back_to_dr_restarts_the_error_from_that_sample(tmp_path):
    path, data = two_robot_file(tmp_path, theta1=math.pi)
    cfg = two_robot_config(path, initial_pl=(1,))  # robot 1 starts as PL, returns at step 5
    _, state, errs = run(cfg, 12, switch=lambda k: torch.tensor([[False, k == 5]]))
    off = data.offset[1, :, 0]
    assert errs[4] == 0.0  # a PL has no error
    # the switch acts at the start of step 5 (sample 5); after step k the error is at k + 1
    for k in range(5, 12):
        assert errs[k] == pytest.approx(off[k + 1] - off[5], abs=1e-6)
    assert int(state.mode[0, 1]) == DR and int(state.mode[0, 0]) == DR


def test_config_checks_the_dataset_against_the_fields(tmp_path):
    path, _ = two_robot_file(tmp_path)
    with pytest.raises(ValueError, match="N=3"):
        two_robot_config(path, N=3, initial_pl=0)
    with pytest.raises(ValueError, match="dt="):
        two_robot_config(path, dt=0.05)
    with pytest.raises(ValueError, match="T="):
        two_robot_config(path, T=5.0)
    with pytest.raises(ValueError, match="trajectories="):
        two_robot_config(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="trajectories=None"):
        make_config("cylinder10", trajectories=None)
    with pytest.raises(ValueError, match="comm_off"):
        make_config("cylinder10", comm_off=((5.0, 1.0),))
    with pytest.raises(ValueError, match="placement"):
        make_config("cylinder10", placement="shuffled")
    for name in ("sensor_height", "sensing_range"):
        with pytest.raises(ValueError, match=name):
            make_config("cylinder10", **{name: 0.0})
    with pytest.raises(ValueError, match="detection_rate"):
        make_config("cylinder10", detection_rate=-1.0)


def test_random_placements_rotate_and_shift_within_the_cylinder():
    cfg = make_config("cylinder10")
    sim = Simulator(cfg)
    state = sim.init(64, torch.Generator().manual_seed(0))
    angle, shift = state.placement[..., 0], state.placement[..., 1]
    assert float(angle.min()) >= 0 and float(angle.max()) < 2 * math.pi
    assert float(angle.std()) > 1.0  # spread over the circle
    z = cfg.trajectory_data.cylindrical()[1]
    low = torch.as_tensor(-z.min(axis=1), dtype=torch.float32)
    high = torch.as_tensor(cfg.trajectory_data.height - z.max(axis=1), dtype=torch.float32)
    assert bool(((shift >= low - 1e-6) & (shift <= high + 1e-6)).all())
    with pytest.raises(ValueError, match="generator"):
        sim.init(2)
    # identity replays the dataset: the positions at t = 0 are the recorded ones
    same = Simulator(cfg.replace(placement="identity"))
    pos = same.positions(same.init(1))[0].double().numpy()
    theta, z0 = cfg.trajectory_data.cylindrical()
    assert np.allclose(np.arctan2(pos[:, 1], pos[:, 0]) % (2 * math.pi), theta[:, 0] % (2 * math.pi), atol=1e-5)
    assert np.allclose(pos[:, 2], z0[:, 0], atol=1e-6)


def test_rotating_the_whole_experiment_changes_nothing_in_expectation(tmp_path):
    data = trajectories.builtin("cylinder10")
    c, s = math.cos(1.0), math.sin(1.0)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    turned = trajectories.TrajectoryData(time=data.time, truth=data.truth @ rot.T,
                                         dead_reckoned=data.dead_reckoned @ rot.T,
                                         radius=data.radius, height=data.height)
    path = tmp_path / "turned.npz"
    trajectories.save(turned, path)
    base = make_config("cylinder10", T=100.0)
    policy = AdaptiveSwitching(alpha=0.01, rate="effective")
    a = evaluate(policy, base, 32, seed=3).episode
    b = evaluate(policy, base.replace(trajectories=str(path)), 32, seed=4).episode
    # different seeds: two independent samples of the same distribution (5 standard errors)
    se = math.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    assert abs(a.mean() - b.mean()) < 5 * se
    # the drift error ignores rotations: individual switching, which never interacts,
    # is the same run for run
    ind = IndividualSwitching()
    assert np.allclose(evaluate(ind, base, 8, seed=3).episode,
                       evaluate(ind, base.replace(trajectories=str(path)), 8, seed=3).episode)


def test_formation_middle_robot_sees_both_edges_which_do_not_see_each_other():
    cfg = make_config("formation3")
    sim = Simulator(cfg)
    state = sim.init(1)
    for k in range(0, cfg.n_steps + 1, 50):
        vis = sim.interaction_model.visible(state, torch.tensor([k]))[0]
        assert vis[1, 0] and vis[1, 2] and not vis[0, 2], k


def test_spatial_batch_equals_single_runs():
    cfg = make_config("cylinder10", T=20.0)
    sim = Simulator(cfg)
    B = 4
    g = torch.Generator().manual_seed(5)
    batch = sim.init(B, g)
    singles = [batch.select(slice(i, i + 1)) for i in range(B)]
    policy_gen = torch.Generator().manual_seed(6)
    for _ in range(cfg.n_steps):
        switch = torch.rand((B, cfg.N), generator=policy_gen) < 0.05
        draws = sim.draw(batch, g)
        sim.apply(batch, switch, draws)
        for i, single in enumerate(singles):
            sim.apply(single, switch[i : i + 1], draws.select(slice(i, i + 1)))
    for i, single in enumerate(singles):
        assert torch.equal(single.mode, batch.mode[i : i + 1])
        assert torch.equal(single.err, batch.err[i : i + 1])
        assert torch.equal(single.window_sum, batch.window_sum[i : i + 1])


@pytest.mark.parametrize("preset", ["cylinder10", "formation3"])
def test_spatial_presets_pass_the_pettingzoo_api_test(preset):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # PettingZoo's test passes reset(options={"options": 1}), which the env says it ignores
        warnings.filterwarnings("ignore", message=r".*reset options \['options'\] are not read")
        parallel_api_test(sacrifice_v0.parallel_env(preset=preset, T=20.0), num_cycles=1000)


@pytest.mark.parametrize("preset", ["cylinder10", "formation3"])
def test_spatial_presets_pass_check_env_specs(preset):
    check_env_specs(SacrificeEnv(batch_size=3, preset=preset, T=5.0), seed=0)


def test_rgb_array_frame_shows_the_robots():
    env = sacrifice_v0.parallel_env(preset="cylinder10", render_mode="rgb_array", T=10.0)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    # the state colours are on the image (every robot starts DR_NotLost: green)
    green = np.array([0x2E, 0x7D, 0x32])
    assert (np.abs(frame.astype(int) - green).sum(axis=2) < 30).sum() > 50
    well_mixed = sacrifice_v0.parallel_env(preset="paper_abm", render_mode="rgb_array", T=1.0)
    well_mixed.reset(seed=0)
    assert well_mixed.render().shape == frame.shape


def test_human_render_runs_headless(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    env = sacrifice_v0.parallel_env(preset="formation3", render_mode="human", T=1.0)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Agg cannot show a window, and says so
        assert env.render() is None
        env.step({a: 0 for a in env.agents})
        env.render()
    env.close()


def test_pl_dagger_state_code_on_spatial_preset():
    env = sacrifice_v0.parallel_env(preset="formation3", T=5.0)
    env.reset(seed=0)
    _, _, _, _, infos = env.step({"robot_0": 1, "robot_1": 0, "robot_2": 0})
    assert infos["robot_0"]["state"] == AgentState.PL_dagger
    assert infos["robot_1"]["state"] == AgentState.PL


def test_line_of_sight_table_equals_the_step_by_step_geometry(monkeypatch):
    from sacrifice_env.models import SpatialInteractions

    cfg = make_config("cylinder10", T=30.0)
    switch_gen = torch.Generator().manual_seed(1)
    switches = [torch.rand((6, cfg.N), generator=switch_gen) < 0.05 for _ in range(cfg.n_steps)]

    def run_all():
        sim = Simulator(cfg)
        g = torch.Generator().manual_seed(2)
        state = sim.init(6, g)
        for s in switches:
            sim.step(state, s, g)
        return state

    with_table = run_all()
    assert with_table.sight.shape[1] == cfg.n_steps + 1
    monkeypatch.setattr(SpatialInteractions, "TABLE_LIMIT", 0)
    without = run_all()
    assert without.sight.shape[1] == 0
    assert int(with_table.window_sum.sum()) > 0  # robots did meet
    for name in ("mode", "err", "window_sum", "productive"):
        assert torch.equal(getattr(with_table, name), getattr(without, name)), name


def test_partial_reset_places_only_the_swarms_it_resets():
    cfg = make_config("cylinder10", T=10.0)
    sim = Simulator(cfg)
    g = torch.Generator().manual_seed(8)
    state = sim.init(4, g)
    for _ in range(5):
        sim.step(state, torch.zeros((4, cfg.N), dtype=torch.bool), g)
    before = state.clone()
    mask = torch.tensor([False, True, False, False])
    sim.reset(state, mask, generator=g)
    keep = ~mask
    for name in ("placement", "sight", "err", "t"):
        assert torch.equal(getattr(state, name)[keep], getattr(before, name)[keep]), name
    assert int(state.t[1]) == 0 and not torch.equal(state.placement[1], before.placement[1])
    assert torch.equal(state.sight[1], sim.interaction_model.table(state.placement[1:2])[0])
