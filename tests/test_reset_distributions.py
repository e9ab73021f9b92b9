"""The reset distributions for training: a random initial state and a random r_int per swarm.

Both are drawn per swarm at every reset from the caller's generator, in the core, so the
PettingZoo and TorchRL envs get them unchanged. The default config keeps the paper's start.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from sacrifice_env import AgentState, Simulator, make_config, sacrifice_v0
from sacrifice_env.core import DR, PL
from sacrifice_env.torchrl_env import SacrificeEnv


def _start(preset="meanfield", B=4000, seed=0, **fields):
    cfg = make_config(preset, T=10.0, **fields)
    sim = Simulator(cfg)
    state = sim.init(B, torch.Generator().manual_seed(seed))
    return cfg, sim, state


def test_default_is_the_papers_start_and_draws_nothing():
    cfg, sim, state = _start(initial_pl=3, B=5)
    assert cfg.initial_state == "paper" and cfg.r_int_range is None
    assert (state.mode[:, :3] == PL).all() and (state.mode[:, 3:] == DR).all()
    assert (state.err == 0).all() and (state.age == 0).all()
    assert (state.r_int == cfg.r_int).all()
    gen = torch.Generator().manual_seed(4)
    before = gen.get_state()
    sim.init(5, gen)
    assert torch.equal(gen.get_state(), before)  # the paper's start uses no randomness


@pytest.mark.parametrize("pl_max", [0.0, 0.5, 1.0])
def test_random_start_pl_count_is_uniform_up_to_its_maximum(pl_max):
    cfg, sim, state = _start(initial_state="random", random_pl_max=pl_max)
    n_pl = (state.mode == PL).sum(dim=1).numpy()
    most = round(pl_max * cfg.N)
    assert n_pl.min() == 0 and n_pl.max() == most
    if most:
        # uniform on 0..most: every count appears, the mean within 5 standard errors
        assert len(np.unique(n_pl)) == most + 1
        sd = math.sqrt(((most + 1) ** 2 - 1) / 12 / len(n_pl))
        assert abs(n_pl.mean() - most / 2) < 5 * sd
    # which robots are PLs is uniform: every robot is one in about the same share of swarms
    share = (state.mode == PL).double().mean(dim=0)
    assert torch.allclose(share, share.mean().expand_as(share), atol=0.04)


def test_random_start_has_lost_drs_with_a_per_swarm_probability():
    cfg, sim, state = _start(initial_state="random")
    code = sim.agent_state(state)
    dr = code <= AgentState.DR_Lost
    lost_share = ((code == AgentState.DR_Lost).sum(1) / dr.sum(1).clamp(min=1)).numpy()
    # the probability is uniform on [0, 1] per swarm: shares spread over the whole range,
    # with mean 1/2 (tolerance: five standard errors of a uniform's mean)
    assert lost_share.min() < 0.05 and lost_share.max() > 0.95
    assert abs(lost_share.mean() - 0.5) < 5 * math.sqrt(1 / 12 / len(lost_share))
    # the observation agrees: lost flag and gamma past the threshold
    obs = sim.observe(state, code)
    assert torch.equal(obs[..., 1] > 0.5, code == AgentState.DR_Lost)
    assert (obs[..., 0][code == AgentState.DR_Lost] > cfg.gamma_thresh).all()
    assert (obs[..., 0][code == AgentState.PL] == 0).all()


def test_random_start_deterministic_loss_places_drs_on_their_clock():
    cfg, sim, state = _start("paper_abm", initial_state="random", B=2000)
    code = sim.agent_state(state)
    L = cfg.tau_L_steps
    not_lost, lost = code == AgentState.DR_NotLost, code == AgentState.DR_Lost
    assert (state.age[not_lost] >= 0).all() and (state.age[not_lost] < L).all()
    assert (state.age[lost] > L).all() and (state.age[lost] <= 2 * L).all()
    # with nobody to correct them, a not-lost DR at age a is lost on the first step whose
    # end is past tau_L on its clock: step floor(L - a) + 1
    solo = make_config("paper_abm", T=10.0, N=5, initial_state="random", random_pl_max=0.0,
                       r_int=0.0)
    sim1 = Simulator(solo)
    gen = torch.Generator().manual_seed(3)
    st = sim1.init(64, gen)
    nl = sim1.agent_state(st) == AgentState.DR_NotLost
    due = torch.floor(solo.tau_L_steps - st.age) + 1
    keep = torch.zeros(64, 5, dtype=torch.bool)
    lost_at = torch.zeros(64, 5)
    for k in range(1, int(solo.tau_L_steps) + 2):
        res = sim1.step(st, keep, gen)
        lost_at = torch.where((res.code == AgentState.DR_Lost) & (lost_at == 0), float(k), lost_at)
    assert nl.sum() > 100
    assert torch.equal(lost_at[nl], due[nl])


def test_random_start_under_drift_loss_starts_at_zero_error():
    cfg, sim, state = _start("cylinder10", initial_state="random", B=50)
    assert (state.err == 0).all() and (state.age == 0).all()
    assert (state.mode == PL).sum(1).max() > 0


@pytest.mark.parametrize("interactions", ["poisson", "periodic"])
def test_r_int_range_is_log_uniform_per_swarm(interactions):
    cfg, sim, state = _start(interactions=interactions, r_int_range=(0.01, 100.0), B=4000)
    logs = torch.log10(state.r_int).numpy()
    assert logs.min() >= -2 and logs.max() <= 2
    # uniform on [-2, 2] in log10: mean 0 and variance 16/12, within 5 standard errors
    assert abs(logs.mean()) < 5 * math.sqrt(16 / 12 / len(logs))
    assert abs(np.quantile(logs, 0.25) + 1) < 0.1 and abs(np.quantile(logs, 0.75) - 1) < 0.1


def test_a_mixture_of_ranges_picks_one_per_swarm_then_draws_log_uniformly_inside():
    ranges = ((0.01, 100.0), (0.2, 3.0))
    cfg, sim, state = _start(r_int_range=ranges, B=20000)
    assert cfg.r_int_ranges == ranges and cfg.max_r_int == 100.0
    rates = state.r_int.numpy()
    assert rates.min() >= 0.01 and rates.max() <= 100.0
    # half the swarms draw from the whole range, of which log(15) / log(1e4) lies in
    # [0.2, 3], and the other half all lie there: 0.5 + 0.5 * 0.294 = 0.647; the standard
    # error is 0.0034, the tolerance 5 of them
    inside = (rates >= 0.2) & (rates <= 3.0)
    assert abs(inside.mean() - (0.5 + 0.5 * math.log(15) / math.log(1e4))) < 0.017
    # outside [0.2, 3] only the whole range draws, log-uniformly: equal shares below 0.2
    # and above 3 in proportion to their log widths, log(20) : log(33.3)
    below, above = (rates < 0.2).mean(), (rates > 3.0).mean()
    assert abs(below / (below + above) - math.log(20) / math.log(20 / 0.03)) < 0.03


def test_a_single_range_draws_as_before_and_a_one_pair_mixture_is_the_same_range():
    single = _start(r_int_range=(0.1, 10.0), B=64, seed=3)
    nested = _start(r_int_range=((0.1, 10.0),), B=64, seed=3)
    assert single[0].r_int_ranges == ((0.1, 10.0),) and single[0].r_int_range == (0.1, 10.0)
    assert torch.equal(single[2].r_int, nested[2].r_int)
    # the old draw: one uniform per swarm, exponentiated between the logs of the bounds
    u = torch.rand(64, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    expected = torch.exp(math.log(0.1) + (math.log(10.0) - math.log(0.1)) * u)
    assert torch.allclose(single[2].r_int, expected)


@pytest.mark.parametrize("interactions", ["poisson", "periodic"])
def test_each_swarm_interacts_at_its_own_drawn_rate(interactions):
    cfg = make_config("meanfield", T=100.0, N=6, interactions=interactions,
                      r_int_range=(0.1, 10.0))
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(5)
    state = sim.init(200, gen)
    events = torch.zeros(200)
    for _ in range(cfg.n_steps):
        events += sim.draw(state, gen).ev_valid.sum(dim=1)
        state.t += 1
    expected = state.r_int * cfg.T
    if interactions == "periodic":  # floor(T r_int) events by time T, exactly
        assert torch.all((events - torch.floor(expected + 1e-9)).abs() < 0.5)
    else:  # Poisson counts: within 5 standard deviations of each swarm's own mean
        assert torch.all((events - expected).abs() < 5 * expected.sqrt() + 1)


def test_partial_reset_draws_anew_only_for_the_reset_swarms():
    cfg = make_config("meanfield", T=10.0, initial_state="random", r_int_range=(0.01, 100.0))
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(0)
    state = sim.init(8, gen)
    before = state.clone()
    mask = torch.tensor([True, False] * 4)
    sim.reset(state, mask, generator=gen)
    assert torch.equal(state.r_int[~mask], before.r_int[~mask])
    assert torch.equal(state.mode[~mask], before.mode[~mask])
    assert (state.r_int[mask] != before.r_int[mask]).all()


def test_the_same_seed_gives_the_same_random_start():
    a = _start(initial_state="random", r_int_range=(0.1, 10.0), B=16, seed=9)[2]
    b = _start(initial_state="random", r_int_range=(0.1, 10.0), B=16, seed=9)[2]
    c = _start(initial_state="random", r_int_range=(0.1, 10.0), B=16, seed=10)[2]
    for name in ("mode", "err", "age", "r_int"):
        assert torch.equal(getattr(a, name), getattr(b, name))
    assert not torch.equal(a.r_int, c.r_int)


def test_randomised_reset_needs_a_generator():
    cfg = make_config("meanfield", T=10.0, initial_state="random")
    with pytest.raises(ValueError, match="generator"):
        Simulator(cfg).init(2)


@pytest.mark.parametrize("field, bad, match", [
    ("initial_state", "uniform", "initial_state='uniform' unknown"),
    ("random_pl_max", 1.5, r"random_pl_max=1.5 out of range: .*\[0, 1\]"),
    ("random_pl_max", -0.1, "random_pl_max"),
    ("r_int_range", (10.0, 1.0), "r_int_range=.* 0 < low <= high"),
    ("r_int_range", (0.0, 1.0), "r_int_range"),
    ("r_int_range", (1.0, float("nan")), "r_int_range"),
    ("r_int_range", (1.0, 2.0, 3.0), "r_int_range"),
    ("r_int_range", "1,2", "r_int_range"),
    ("r_int_range", (1.0, 1e6), "r_int_range=.*events per step"),
    ("r_int_range", ((0.1, 1.0), (3.0, 2.0)), "r_int_range=.* 0 < low <= high"),
    ("r_int_range", ((0.1, 1.0), (3.0,)), "r_int_range=.*sequence of such pairs"),
    ("r_int_range", ((0.1, 1.0), (1.0, 1e6)), "r_int_range=.*events per step"),
    ("r_int_range", (), "r_int_range"),
])
def test_bad_reset_fields_are_rejected_naming_the_field(field, bad, match):
    with pytest.raises(ValueError, match=match):
        make_config("meanfield", **{field: bad})


def test_r_int_range_is_rejected_for_spatial_interactions():
    with pytest.raises(ValueError, match="r_int_range applies to well-mixed"):
        make_config("cylinder10", r_int_range=(0.1, 1.0))


def test_r_int_range_and_per_swarm_rates_do_not_mix():
    cfg = make_config("meanfield", r_int_range=(0.1, 1.0))
    with pytest.raises(ValueError, match="not both"):
        Simulator(cfg, r_int=[1.0, 2.0])


def test_pettingzoo_env_draws_a_start_per_reset():
    env = sacrifice_v0.parallel_env(preset="meanfield", T=25.0, initial_state="random",
                                    r_int_range=(0.01, 100.0))
    starts = []
    for seed in range(20):
        _, infos = env.reset(seed=seed)
        starts.append([infos[a]["state"] for a in env.agents])
    starts = np.array(starts)
    assert (starts == AgentState.PL).any() and (starts == AgentState.DR_Lost).any()
    assert len({tuple(s) for s in starts}) > 15  # different starts for different seeds
    _, again = env.reset(seed=3)
    assert [again[a]["state"] for a in env.agents] == list(starts[3])


@pytest.mark.parametrize("r_int_range", [(0.01, 100.0), ((0.01, 100.0), (0.2, 3.0))])
def test_torchrl_env_with_reset_distributions_passes_check_env_specs(r_int_range):
    env = SacrificeEnv(batch_size=4, preset="meanfield", T=5.0, initial_state="random",
                       r_int_range=r_int_range)
    check_env_specs(env, seed=0)
    env.set_seed(1)
    td = env.reset()
    rates = env._swarms.r_int.clone()
    td["_reset"] = torch.tensor([[True], [False], [False], [True]])
    env.reset(td)
    assert torch.equal(env._swarms.r_int[1:3], rates[1:3])
    assert (env._swarms.r_int[[0, 3]] != rates[[0, 3]]).all()
