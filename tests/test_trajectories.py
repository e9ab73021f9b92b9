"""Trajectories on the cylinder: the generator's physics, the file format and its checks,
the shipped datasets, and the calibration to the paper's section 6."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sacrifice_env import trajectories as tr

ERR_THRESH = -math.log(1 - 0.4)  # m, with dp0 = 1


@pytest.fixture(scope="module")
def small():
    return tr.generate(n_robots=3, duration=20.0, seed=5)


@pytest.fixture(scope="module")
def many():
    """A hundred robots for 200 s: enough climbing, flat and turning windows to compare."""
    return tr.generate(n_robots=100, seed=11)


def fields(data: tr.TrajectoryData) -> dict:
    return {"format": tr.FORMAT, "units": "m", "time": data.time, "truth": data.truth,
            "dead_reckoned": data.dead_reckoned, "radius": data.radius, "height": data.height}


def assert_same(a: tr.TrajectoryData, b: tr.TrajectoryData) -> None:
    for name in ("time", "truth", "dead_reckoned"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.radius, a.height) == (b.radius, b.height)


# --- the generator ----------------------------------------------------------------------
def test_generate_is_deterministic_per_seed_and_differs_across_seeds():
    a = tr.generate(n_robots=3, duration=10.0, seed=1)
    assert_same(a, tr.generate(n_robots=3, duration=10.0, seed=1))
    b = tr.generate(n_robots=3, duration=10.0, seed=2)
    assert not np.array_equal(a.truth, b.truth)
    assert not np.array_equal(a.offset, b.offset)


def test_shape_time_and_properties(small):
    assert small.truth.shape == small.dead_reckoned.shape == (3, 201, 3)
    assert (small.N, small.n_samples) == (3, 201)
    assert small.dt == pytest.approx(0.1)
    assert small.duration == pytest.approx(20.0)
    assert small.time[0] == 0.0
    np.testing.assert_allclose(np.diff(small.time), 0.1, rtol=1e-9)
    np.testing.assert_array_equal(small.offset, small.dead_reckoned - small.truth)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), radius=st.floats(0.05, 0.5), height=st.floats(0.1, 1.5))
def test_truth_lies_on_the_surface_inside_the_rim_bands(seed, radius, height):
    data = tr.generate(n_robots=3, duration=30.0, seed=seed, radius=radius, height=height)
    r = np.hypot(data.truth[..., 0], data.truth[..., 1])
    np.testing.assert_allclose(r, radius, atol=1e-5)
    z = data.truth[..., 2]
    margin = tr.Walk().margin
    assert z.min() >= margin - 1e-5 and z.max() <= height - margin + 1e-5
    theta, zc = data.cylindrical()
    np.testing.assert_allclose(radius * np.cos(theta), data.truth[..., 0], atol=1e-5)
    np.testing.assert_array_equal(zc, z)


def test_start_positions_spread_over_the_surface():
    theta, z = tr.generate(n_robots=400, duration=1.0, seed=3).cylindrical()
    counts, _ = np.histogram(theta[:, 0], bins=4, range=(-math.pi, math.pi))
    assert counts.min() > 60  # 100 expected per quarter turn
    assert z[:, 0].min() < 0.1 and z[:, 0].max() > 0.5


def test_speeds_are_those_of_a_small_climbing_robot():
    data = tr.builtin("cylinder10")
    speed = np.linalg.norm(np.diff(data.truth, axis=1), axis=-1) / data.dt
    moving = speed > 0.001
    assert 0.01 <= np.median(speed[moving]) <= 0.03
    assert speed.max() < 0.03
    assert 0.5 < moving.mean() < 1.0  # stop-and-go: mostly moving, some pauses


def _windows(data: tr.TrajectoryData, k: int = 10):
    """Per k-step window: the growth rate of the dead-reckoning error (m/s), the window's
    vertical share of the displacement, how far the heading turned (rad), and whether the
    robot moved throughout."""
    theta, z = data.cylindrical()
    u = np.unwrap(theta, axis=1) * data.radius
    du, dz = np.diff(u, axis=1), np.diff(z, axis=1)
    moving = np.hypot(du, dz) > 0.005 * data.dt
    heading = np.unwrap(np.arctan2(dz, du), axis=1)
    n = du.shape[1] - k + 1
    moved = np.lib.stride_tricks.sliding_window_view(moving, k, axis=1).all(-1)[:, :n]
    turned = np.abs(heading[:, k - 1:] - heading[:, :n])
    Du, Dz = u[:, k:] - u[:, :-k], z[:, k:] - z[:, :-k]
    vertical = Dz / np.maximum(np.hypot(Du, Dz), 1e-12)
    o = data.offset
    growth = np.linalg.norm(o[:, k:] - o[:, :-k], axis=-1) / (k * data.dt)
    return growth, vertical, turned, moved


def test_dead_reckoning_degrades_faster_while_climbing(many):
    growth, vertical, turned, moved = _windows(many)
    straight = moved & (turned < 0.3)
    climbing = straight & (vertical > 0.8)
    flat = straight & (np.abs(vertical) < 0.3)
    assert climbing.sum() > 5000 and flat.sum() > 5000
    assert growth[climbing].mean() > 1.1 * growth[flat].mean()


def test_dead_reckoning_degrades_faster_while_turning(many):
    growth, _, turned, moved = _windows(many)
    turning = moved & (turned > 0.7)  # sharp turns run at 1 rad/s; diffusion gives ~0.15
    straight = moved & (turned < 0.2)
    assert turning.sum() > 5000 and straight.sum() > 5000
    assert growth[turning].mean() > 1.1 * growth[straight].mean()


def test_error_scale_scales_the_error():
    calm = tr.generate(n_robots=20, duration=50.0, seed=4, imu=tr.ImuModel(error_scale=0.5))
    base = tr.generate(n_robots=20, duration=50.0, seed=4)
    np.testing.assert_array_equal(calm.truth, base.truth)  # the error draws move no robot
    ratio = np.abs(calm.offset).mean() / np.abs(base.offset).mean()
    assert ratio == pytest.approx(0.5, rel=0.05)


@pytest.mark.parametrize(
    "call",
    [
        lambda: tr.generate(n_robots=1),
        lambda: tr.generate(duration=-1.0),
        lambda: tr.generate(duration=10.05, dt=0.1),
        lambda: tr.generate(height=0.03),
        lambda: tr.ImuModel(error_scale=-1.0),
        lambda: tr.ImuModel(velocity_time=0.0),
        lambda: tr.ImuModel(turn_gain=0.5),
        lambda: tr.ImuModel(misalignment=(0.02, 0.01)),
        lambda: tr.Walk(speed=(0.02, 0.01)),
        lambda: tr.Walk(pause_time=math.nan),
    ],
)
def test_bad_generator_arguments_raise(call):
    with pytest.raises(ValueError):
        call()


# --- formation --------------------------------------------------------------------------
def test_formation_shifts_one_robot_along_the_axis(small):
    shifts = (0.0, 0.005, 0.010)
    f = tr.formation(small, robot=1, shifts=shifts)
    assert f.N == 3
    for i, dz in enumerate(shifts):
        np.testing.assert_array_equal(f.truth[i, :, :2], small.truth[1, :, :2])
        np.testing.assert_array_equal(f.truth[i, :, 2], small.truth[1, :, 2] + dz)
        np.testing.assert_allclose(f.offset[i], small.offset[1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(f.time, small.time)


def test_formation_rejects_a_bad_robot_or_a_shift_off_the_cylinder(small):
    with pytest.raises(ValueError, match="robot"):
        tr.formation(small, robot=3)
    with pytest.raises(ValueError, match="truth"):
        tr.formation(small, shifts=(0.0, small.height))


# --- the file ---------------------------------------------------------------------------
def test_save_load_round_trip(small, tmp_path):
    path = tmp_path / "sub" / "data.npz"
    tr.save(small, path)
    assert_same(tr.load(path), small)
    assert not list(path.parent.glob(".*.tmp"))  # written through a temporary file


def test_load_converts_lengths_to_metres(small, tmp_path):
    path = tmp_path / "mm.npz"
    f = fields(small)
    np.savez(path, **{**f, "units": "mm", "truth": f["truth"] * 1000,
                      "dead_reckoned": f["dead_reckoned"] * 1000,
                      "radius": f["radius"] * 1000, "height": f["height"] * 1000})
    data = tr.load(path)
    np.testing.assert_allclose(data.truth, small.truth, rtol=1e-12)
    np.testing.assert_allclose(data.dead_reckoned, small.dead_reckoned, rtol=1e-12)
    assert data.radius == pytest.approx(small.radius) and data.height == pytest.approx(small.height)


def test_a_missing_file_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        tr.load(tmp_path / "nothing.npz")


def test_a_file_that_is_not_an_npz_raises(small, tmp_path):
    text = tmp_path / "text.npz"
    text.write_text("time,x,y,z\n0,1,2,3\n")
    with pytest.raises(ValueError, match="not a .npz"):
        tr.load(text)
    npy = tmp_path / "array.npy"
    np.save(npy, small.truth)
    with pytest.raises(ValueError, match="not a .npz"):
        tr.load(npy)


def _bad(f: dict, name: str) -> dict:
    """``f`` with one thing wrong, as named."""
    f = dict(f)
    t, truth = f["time"].copy(), f["truth"].copy()
    if name == "format":
        f["format"] = "sacrifice-trajectories/2"
    elif name == "format type":
        f["format"] = np.array(1.0)
    elif name == "units":
        f["units"] = "inch"
    elif name == "time 2-D":
        f["time"] = t[None, :]
    elif name == "time non-monotone":
        t[[5, 6]] = t[[6, 5]]
        f["time"] = t
    elif name == "time non-uniform":
        t[5] += 1e-3 * (t[1] - t[0])
        f["time"] = t
    elif name == "time not from 0":
        f["time"] = t + 1.0
    elif name == "time NaN":
        t[3] = np.nan
        f["time"] = t
    elif name == "truth NaN":
        truth[0, 4, 1] = np.nan
        f["truth"] = truth
    elif name == "dead_reckoned inf":
        dr = f["dead_reckoned"].copy()
        dr[1, 2, 0] = np.inf
        f["dead_reckoned"] = dr
    elif name == "truth too short":
        f["truth"] = truth[:, :-1]
    elif name == "truth not xyz":
        f["truth"] = truth[..., :2]
    elif name == "truth ragged":
        f["truth"] = np.array([truth[0], truth[1, :-1]], dtype=object)
    elif name == "dead_reckoned mismatched":
        f["dead_reckoned"] = f["dead_reckoned"][:2]
    elif name == "truth one robot":
        f["truth"], f["dead_reckoned"] = truth[:1], f["dead_reckoned"][:1]
    elif name == "truth off the surface":
        truth[2, 7, :2] *= 1.1
        f["truth"] = truth
    elif name == "truth below the base":
        truth[0, 9, 2] = -0.2 * f["radius"]
        f["truth"] = truth
    elif name == "truth above the top":
        truth[1, 9, 2] = f["height"] + 0.2 * f["radius"]
        f["truth"] = truth
    elif name.startswith(("radius", "height")):
        key, value = name.split(" ", 1)
        f[key] = {"zero": 0.0, "negative": -1.0, "NaN": np.nan, "inf": np.inf,
                  "array": np.array([0.15, 0.15])}[value]
    else:
        raise AssertionError(name)
    return f


BAD = [
    "format", "format type", "units", "time 2-D", "time non-monotone", "time non-uniform",
    "time not from 0", "time NaN", "truth NaN", "dead_reckoned inf", "truth too short",
    "truth not xyz", "truth ragged", "dead_reckoned mismatched", "truth one robot",
    "truth off the surface", "truth below the base", "truth above the top",
    *(f"{key} {v}" for key in ("radius", "height") for v in ("zero", "negative", "NaN", "inf", "array")),
]


@pytest.mark.parametrize("case", BAD)
def test_a_bad_file_raises_naming_the_file_and_the_field(small, tmp_path, case):
    path = tmp_path / "bad.npz"
    np.savez(path, **_bad(fields(small), case))
    with pytest.raises(ValueError) as info:
        tr.load(path)
    message = str(info.value)
    assert str(path) in message
    assert message.split(": ", 1)[1].startswith(case.split(" ")[0]), message


@pytest.mark.parametrize("key", tr.KEYS)
def test_a_missing_key_raises_naming_it(small, tmp_path, key):
    path = tmp_path / "missing.npz"
    np.savez(path, **{k: v for k, v in fields(small).items() if k != key})
    with pytest.raises(ValueError, match=f"{path}: missing key '{key}'"):
        tr.load(path)


def test_data_built_in_memory_is_checked_and_read_only(small):
    with pytest.raises(ValueError, match="radius"):
        tr.TrajectoryData(small.time, small.truth, small.dead_reckoned, radius=0.3,
                          height=small.height)
    with pytest.raises(ValueError):
        small.truth[0, 0, 0] = 1.0


# --- the shipped datasets ---------------------------------------------------------------
def test_the_shipped_dataset_loads():
    data = tr.builtin("cylinder10")
    assert (data.N, data.n_samples) == (10, 2001)
    assert data.dt == pytest.approx(0.1) and data.duration == pytest.approx(200.0)
    assert data.radius == 0.15 and data.height == 0.6
    assert tr.builtin("cylinder10") is data
    assert not data.truth.flags.writeable and not data.dead_reckoned.flags.writeable
    assert tr.shipped_path().stat().st_size < 1_000_000


def test_the_formation_dataset_is_one_robot_three_times():
    f = tr.builtin("formation3")
    data = tr.builtin("cylinder10")
    r = tr.FORMATION_ROBOT
    assert f.N == 3
    np.testing.assert_array_equal(f.truth[2, :, 2], data.truth[r, :, 2] + 0.010)
    np.testing.assert_allclose(f.offset, np.broadcast_to(data.offset[r], f.offset.shape),
                               rtol=0, atol=1e-12)


def test_an_unknown_dataset_name_lists_the_valid_ones():
    with pytest.raises(ValueError, match="cylinder10.*formation3"):
        tr.builtin("cylinder11")


def test_the_shipped_dataset_matches_the_paper_without_interactions():
    s = tr.loss_statistics(tr.builtin("cylinder10"), dp0=1.0, gamma_thresh=0.4, tau_p=20.0)
    assert s.err_thresh == pytest.approx(0.5108, abs=1e-4)
    assert 0.016 <= s.fixed <= 0.024  # paper: 0.02
    assert 0.12 <= s.individual <= 0.155  # paper: 0.138
    assert s.n_corrections + s.n_never_lost == 10 * 2000
    # the renewal argument: productivity ~ tau / (tau + tau_p + dt)
    tau = s.mean_time_to_lost
    assert s.individual == pytest.approx(tau / (tau + 20.1), rel=0.1)


# --- loss statistics on a hand-built error ------------------------------------------------
def test_loss_statistics_replays_a_steady_drift_exactly():
    T, dt = 2001, 0.1
    time = np.arange(T) * dt
    truth = np.zeros((2, T, 3))
    truth[..., 0], truth[..., 2] = 0.15, 0.3  # two robots standing still
    drift = ERR_THRESH / 2.55  # m/s: lost 26 samples (2.6 s) after every correction
    dead = truth.copy()
    dead[..., 1] = drift * time
    s = tr.loss_statistics(tr.TrajectoryData(time, truth, dead, radius=0.15, height=0.6))
    assert s.mean_time_to_lost == pytest.approx(2.6)
    assert (s.n_corrections, s.n_never_lost) == (2 * 1975, 2 * 25)
    assert s.fixed == pytest.approx(25 / 2000)
    # samples 1..25, then a restart every 26 + 201 samples with 26 productive ones
    # (refs 227, 454, ..., 1816)
    assert s.individual == pytest.approx((25 + 8 * 26) / 2000)


def test_loss_statistics_rejects_bad_parameters(small):
    with pytest.raises(ValueError, match="gamma_thresh"):
        tr.loss_statistics(small, gamma_thresh=1.0)


# --- the command ------------------------------------------------------------------------
def test_the_command_writes_a_loadable_file_and_prints_the_statistics(tmp_path, capsys):
    path = tmp_path / "out.npz"
    tr.main(["--out", str(path), "--seed", "3", "--robots", "4", "--duration", "30"])
    data = tr.load(path)
    assert (data.N, data.n_samples) == (4, 301)
    assert_same(data, tr.generate(n_robots=4, duration=30.0, seed=3))
    out = capsys.readouterr().out
    assert "fixed" in out and "individual" in out
