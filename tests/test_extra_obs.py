"""The observation columns beyond the paper's: ``observe_corrective`` (a DR's windowed
meetings with a PL) and ``tau_memory`` (the rate of all interactions under an exponential
memory). Exact counts from hand-built steps, the memory's closed form, their bounds, the
standard API checks, and the learned actor's scaling of them."""

from __future__ import annotations

import math
import warnings

import pytest
import torch
from pettingzoo.test import parallel_api_test
from torchrl.envs.utils import check_env_specs

from conftest import hand_draws, no_switch, regime_obs, robot_obs, set_robot, switch_of
from sacrifice_env import EXTRA_FIELDS, OBS_DIM, OBS_FIELDS, TYPE_FIELDS, Simulator, make_config
from sacrifice_env.config import observation_fields
from sacrifice_env.sacrifice_v0 import parallel_env
from sacrifice_env.torchrl_env import SacrificeEnv

BASE = dict(N=6, dt=1.0, T=100.0, loss="poisson", r_L=0.1, interactions="poisson", r_int=1.0,
            collaboration="basic", tau_p=5.0, pl_dagger="deterministic")


def make_sim(**overrides) -> Simulator:
    return Simulator(make_config(None, **{**BASE, **overrides}))


def column(sim, state, name: str) -> list[float]:
    return sim.observe(state)[0, :, sim.cfg.obs_fields.index(name)].tolist()


def counts(sim, state, name: str) -> list[int]:
    """A windowed rate of swarm 0 read back as the count (the window covers t * dt here)."""
    covered = min(int(state.t[0]), sim.cfg.window_steps) * sim.cfg.dt
    return [round(r * covered) for r in column(sim, state, name)]


# --- the columns and their order ------------------------------------------------------------
def test_each_option_appends_its_column_after_the_others():
    assert make_config(None, **BASE).obs_fields == OBS_FIELDS
    assert make_config(None, **BASE, observe_corrective=True).obs_fields == OBS_FIELDS + (
        "rate_corrective",)
    assert make_config(None, **BASE, tau_memory=10.0).obs_fields == OBS_FIELDS + (
        "rate_all_memory",)
    both = make_config(None, **BASE, observe_corrective=True, tau_memory=10.0,
                       r_L_factor=(1.0, 2.0, 1.0, 1.0, 1.0, 1.0))
    assert both.obs_fields == OBS_FIELDS + TYPE_FIELDS + EXTRA_FIELDS
    assert both.obs_dim == OBS_DIM + 4
    assert observation_fields() == OBS_FIELDS  # what a policy saved before the options reads


@pytest.mark.parametrize("value", [1, 0, "True", None, 1.0])
def test_observe_corrective_takes_only_a_bool(value):
    with pytest.raises(ValueError, match=r"observe_corrective=.* out of range: must be True or False"):
        make_config(None, **BASE, observe_corrective=value)


@pytest.mark.parametrize("value, allowed", [
    (0.0, r"\(0, inf\)"), (-5.0, r"\(0, inf\)"), (math.nan, r"\(0, inf\)"),
    (math.inf, r"\(0, inf\)"), ("10", r"\(0, inf\)"), (0.5, r">= dt=1.0"),
])
def test_tau_memory_is_refused_outside_its_range(value, allowed):
    with pytest.raises(ValueError, match=rf"tau_memory=.* out of range: must be .*{allowed}"):
        make_config(None, **BASE, tau_memory=value)


# --- rate_corrective -------------------------------------------------------------------------
def test_corrective_counts_only_a_dr_meeting_a_pl_for_the_dr():
    sim = make_sim(observe_corrective=True, tau_window=20.0)
    plain = make_sim(tau_window=20.0)
    states = [s.init(1) for s in (sim, plain)]
    for s, state in zip((sim, plain), states):
        set_robot(s, state, 1, "DR", lost=True)
        set_robot(s, state, 2, "PL")
        set_robot(s, state, 3, "PL_dagger", pd_needed=50)
        set_robot(s, state, 4, "PL")
        set_robot(s, state, 5, "PL_dagger", pd_needed=50)
    # the robot the pair counts for: a DR (lost or not) meeting a PL, and nobody else
    pairs = {(0, 1): None, (0, 2): 0, (3, 1): None, (2, 3): None, (2, 4): None,
             (3, 5): None, (5, 0): None, (4, 1): 1, (1, 2): 1}
    for pair, counted in pairs.items():
        before = counts(sim, states[0], "rate_corrective")
        for s, state in zip((sim, plain), states):
            s.apply(state, no_switch(s), hand_draws(s, [pair]))
        after = counts(sim, states[0], "rate_corrective")
        assert [a - b for a, b in zip(after, before)] == [int(i == counted) for i in range(6)], pair
        # the paper's columns and the dynamics are those of the config without the option
        assert torch.equal(sim.observe(states[0])[..., :OBS_DIM], plain.observe(states[1]))
        assert torch.equal(states[0].err, states[1].err)


def test_corrective_window_keeps_nothing_from_a_robots_other_modes():
    sim = make_sim(observe_corrective=True, tau_window=20.0)
    state = sim.init(1)
    set_robot(sim, state, 0, "PL")
    set_robot(sim, state, 1, "PL_dagger", pd_needed=50)
    for pair in [(0, 2), (0, 3), (1, 4), (1, 5)]:  # a PL and a PL_dagger meet DRs
        sim.apply(state, no_switch(sim), hand_draws(sim, [pair]))
    sim.apply(state, switch_of(sim, [0]), hand_draws(sim, []))  # the PL becomes a DR
    # robot 0 counted two effective meetings as a PL and keeps them as a DR; none of them
    # could have corrected it, so it counts no corrective one
    assert counts(sim, state, "rate_effective")[:2] == [2, 2]
    assert counts(sim, state, "rate_corrective")[:2] == [0, 0]
    assert counts(sim, state, "rate_corrective")[2:] == [1, 1, 0, 0]  # DRs meeting the PL


def test_corrective_never_exceeds_effective_and_both_stay_in_the_box():
    cfg = make_config("meanfield", r_int=3.0, T=400.0, observe_corrective=True, tau_memory=50.0)
    sim = Simulator(cfg)
    g = torch.Generator().manual_seed(3)
    state = sim.init(16, g)
    high = sim.observation_high()
    eff, corr = cfg.obs_fields.index("rate_effective"), cfg.obs_fields.index("rate_corrective")
    for _ in range(cfg.n_steps // 4):
        switch = torch.rand(16, cfg.N, generator=g) < 0.01
        sim.step(state, switch, g)
        assert bool((state.window_sum[:, 2] <= state.window_sum[:, 1]).all())
        obs = sim.observe(state)
        assert bool((obs >= 0).all()) and bool((obs <= high).all())
    assert float(obs[..., corr].sum()) > 0  # robots did meet PLs
    assert float(obs[..., corr].sum()) < float(obs[..., eff].sum())


# --- rate_all_memory ---------------------------------------------------------------------------
SCRIPT = [[(0, 1)], [], [(0, 2), (0, 3)], [(1, 2)], [], [], [(0, 1), (0, 1), (0, 4)], [], []]


@pytest.mark.parametrize("tau_memory, dt", [(3.0, 1.0), (10.0, 0.5), (1.0, 1.0)])
def test_memory_is_the_weighted_average_of_the_rates_so_far(tau_memory, dt):
    sim = make_sim(tau_memory=tau_memory, dt=dt)
    state = sim.init(1)
    assert column(sim, state, "rate_all_memory") == [0.0] * 6  # nothing seen at t = 0
    a = 1.0 - math.exp(-dt / tau_memory)
    rates = []  # each step's rate of all interactions, per robot, 1/s
    for t, events in enumerate(SCRIPT, start=1):
        sim.apply(state, no_switch(sim), hand_draws(sim, events))
        rates.append([sum(i in e for e in events) / dt for i in range(6)])
        weights = [a * (1.0 - a) ** (t - k) for k in range(1, t + 1)]
        expected = [sum(w * r[i] for w, r in zip(weights, rates)) / sum(weights)
                    for i in range(6)]
        got = column(sim, state, "rate_all_memory")
        assert got == pytest.approx(expected, rel=1e-5, abs=1e-6), f"t={t}"


def test_memory_of_a_steady_rate_is_that_rate():
    # robot 0 meets someone every step: its rate is 1/dt at every step, whatever the weights
    sim = make_sim(tau_memory=7.0, dt=0.5, T=50.0)
    state = sim.init(1)
    for t in range(40):
        sim.apply(state, no_switch(sim), hand_draws(sim, [(0, 1 + t % 5)]))
        assert column(sim, state, "rate_all_memory")[0] == pytest.approx(2.0, rel=1e-5)


def test_memory_estimates_the_swarm_wide_rate_in_a_well_mixed_run():
    # each robot is in an event at rate 2 r_int / N; the memory's average over the last 300 s
    # of a 1000 s run (tau_memory 300 s) has a relative spread of about 1 / sqrt(20), the
    # mean of 64 x 30 of them (not independent: each event counts for two) well under 1%
    r_int, N = 1.0, 30
    cfg = make_config("meanfield", r_int=r_int, tau_memory=300.0)
    sim = Simulator(cfg)
    g = torch.Generator().manual_seed(5)
    state = sim.init(64, g)
    for _ in range(cfg.n_steps):
        sim.step(state, no_switch(sim, 64), g)
    memory = sim.observe(state)[..., cfg.obs_fields.index("rate_all_memory")]
    expected = 2 * r_int / N
    assert float(memory.mean()) == pytest.approx(expected, rel=0.03)
    assert float(memory.std()) / expected == pytest.approx(1 / math.sqrt(20), rel=0.3)


# --- memory_gossip: robots that meet share their memories ---------------------------------------
@pytest.mark.parametrize("value", [1, 0, "True", None])
def test_memory_gossip_takes_only_a_bool(value):
    with pytest.raises(ValueError, match=r"memory_gossip=.* out of range: must be True or False"):
        make_config(None, **BASE, tau_memory=10.0, memory_gossip=value)


def test_memory_gossip_needs_a_memory():
    with pytest.raises(ValueError, match="memory_gossip=True .* give tau_memory"):
        make_config(None, **BASE, memory_gossip=True)


def test_robots_that_meet_take_the_mean_of_their_memories():
    # dt = 1, a = 1 - exp(-1 / tau). Step 1: robots 0 and 1 meet, both hold a (one meeting
    # in a step of 1 s). Step 2: robots 1 and 2 meet: before sharing robot 1 holds
    # (1 - a) a + a and robot 2 holds a; both then hold the mean, robot 0 keeps (1 - a) a.
    # Step 3: robot 3 meets robots 0 and 4 in one step: it and they count one meeting, and
    # it takes the mean of the three memories while 0 and 4 take the mean of theirs and its.
    tau = 4.0
    sim = make_sim(tau_memory=tau, memory_gossip=True)
    a = 1.0 - math.exp(-1.0 / tau)
    state = sim.init(1)

    def observed(t):
        return [m / (1.0 - (1.0 - a) ** t) for m in raw]

    sim.apply(state, no_switch(sim), hand_draws(sim, [(0, 1)]))
    raw = [a, a, 0, 0, 0, 0]
    assert column(sim, state, "rate_all_memory") == pytest.approx(observed(1), rel=1e-5)
    sim.apply(state, no_switch(sim), hand_draws(sim, [(1, 2)]))
    shared = ((1 - a) * a + a + a) / 2
    raw = [(1 - a) * a, shared, shared, 0, 0, 0]
    assert column(sim, state, "rate_all_memory") == pytest.approx(observed(2), rel=1e-5)
    sim.apply(state, no_switch(sim), hand_draws(sim, [(3, 0), (3, 4)]))
    before = [(1 - a) * m + a * c for m, c in zip(raw, [1, 0, 0, 2, 1, 0])]
    raw = [(before[0] + before[3]) / 2, before[1], before[2],
           (before[3] + before[0] + before[4]) / 3, (before[4] + before[3]) / 2, before[5]]
    assert column(sim, state, "rate_all_memory") == pytest.approx(observed(3), rel=1e-5,
                                                                  abs=1e-7)


def test_sharing_keeps_the_swarm_total_of_memories_when_meetings_are_pairs():
    # one meeting a robot a step: sharing moves memory between robots and creates none
    script = [[(0, 1)], [(1, 2), (3, 4)], [], [(2, 5)], [(0, 5), (1, 3)], [(4, 2)]]
    plain, shared = make_sim(tau_memory=3.0), make_sim(tau_memory=3.0, memory_gossip=True)
    states = plain.init(1), shared.init(1)
    for events in script:
        for sim, state in zip((plain, shared), states):
            sim.apply(state, no_switch(sim), hand_draws(sim, events))
        totals = [sum(column(sim, state, "rate_all_memory"))
                  for sim, state in zip((plain, shared), states)]
        assert totals[1] == pytest.approx(totals[0], rel=1e-5)


def test_sharing_narrows_the_estimates_and_leaves_the_dynamics_alone():
    # meanfield at r_int 0.7, memory 500 s, 64 swarms, the state after 750 s: each robot's
    # own memory spreads by about 18% around its swarm's mean (Poisson counts of about 35
    # meetings); shared, by under half that (7% measured). The mean is the same rate (within
    # 1%: a robot in two meetings of one step takes a mean of three, which moves the total a
    # little; 0.2% measured), and a run that does not read the memory is the same run step
    # for step
    cfg = make_config("meanfield", r_int=0.7, T=750.0, observe_corrective=True, tau_memory=500.0)
    from baselines import IndividualSwitching

    spreads, means, codes = [], [], []
    for gossip in (False, True):
        sim = Simulator(cfg.replace(memory_gossip=gossip))
        g = torch.Generator().manual_seed(3)
        state = sim.init(64, g)
        rule = IndividualSwitching()
        rule.reset(sim.cfg, 64, torch.Generator().manual_seed(4))
        trace = []
        for _ in range(cfg.n_steps):
            trace.append(sim.step(state, rule.act(sim.observe(state)), g).code)
        memory = sim.observe(state)[..., cfg.obs_fields.index("rate_all_memory")]
        spreads.append(float((memory.std(dim=1) / memory.mean(dim=1)).mean()))
        means.append(float(memory.mean()))
        codes.append(torch.stack(trace))
    assert spreads[0] == pytest.approx(0.18, rel=0.25)
    assert spreads[1] < 0.5 * spreads[0]
    assert means[1] == pytest.approx(means[0], rel=0.01)
    assert means[0] == pytest.approx(2 * 0.7 / 30, rel=0.03)
    assert torch.equal(codes[0], codes[1])


# --- the environments' API checks ----------------------------------------------------------------
def test_pettingzoo_env_with_both_columns_passes_parallel_api_test():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=r".*reset options \['options'\] are not read")
        env = parallel_env(preset="meanfield", T=50.0, N=5, observe_corrective=True,
                           tau_memory=20.0)
        assert env.observation_space("robot_0").shape == (OBS_DIM + 2,)
        parallel_api_test(env, num_cycles=1_000)


def test_torchrl_env_with_both_columns_passes_check_env_specs():
    env = SacrificeEnv(batch_size=3, preset="paper_abm", T=0.5, N=4, observe_corrective=True,
                       tau_memory=1.0)
    check_env_specs(env, seed=0)
    assert env.observation_spec["agents", "observation"].shape == (3, 4, OBS_DIM + 2)


# --- the learned actor ---------------------------------------------------------------------
def test_actor_scales_the_extra_rates_like_the_paper_ones():
    from train.args import Args
    from train.networks import ObsScale, build_modules, rate_columns

    fields = make_config("meanfield", observe_corrective=True, tau_memory=100.0).obs_fields
    assert [fields[i] for i in rate_columns(fields)] == ["rate_all", "rate_effective",
                                                         "rate_corrective", "rate_all_memory"]
    actor, critic = build_modules(30, Args(), 200.0, fields)
    scale = actor.module[0].module[0]
    assert isinstance(scale, ObsScale)
    obs = torch.zeros(1, 30, len(fields))
    obs[..., rate_columns(fields)] = 0.05  # ten meetings in a 200 s window
    out = scale(obs)
    # the actor drops time_fraction, so the two extra rates are its last inputs
    assert out[..., -2:].flatten().tolist() == pytest.approx([math.log(11.0)] * 60)
    assert out.shape[-1] == len(fields) - 1


def test_the_paper_baselines_run_on_the_wider_observations_as_on_the_paper_ones():
    # they read the paper's columns only, and the options change no dynamics: the same runs
    from baselines import AdaptiveSwitching, FeedbackSwitching
    from sacrifice_env.evaluate import evaluate

    plain = make_config("meanfield", r_int=1.0, T=100.0)
    wide = plain.replace(observe_corrective=True, tau_memory=50.0)
    for policy in (AdaptiveSwitching(alpha=0.01), FeedbackSwitching(1.0, 0.005, 0.015)):
        a = evaluate(policy, plain, 4, seed=3)
        b = evaluate(policy, wide, 4, seed=3)
        assert a.steady.tolist() == b.steady.tolist()


# --- RegimeSwitching, the rule that reads both columns ----------------------------------------
def sure_regime(crossover=0.8):
    from baselines import FeedbackSwitching, RegimeSwitching

    # rates so large that an eligible robot switches in every step, so each action is exact
    pools = {1.0: FeedbackSwitching(1e9, 0.01, 0.02), 10.0: FeedbackSwitching(1e9, 0.1, 0.2)}
    return RegimeSwitching(pools, crossover=crossover, switch_rate=1e9)


def test_regime_switching_acts_on_its_estimate_of_r_int_exactly():
    # N = 30, r_hat = rate_all_memory * N / 2: memory 0.02 is r_hat 0.3, 0.1 is 1.5, 0.5 is 7.5
    policy = sure_regime()
    policy.reset(make_config("meanfield", observe_corrective=True, tau_memory=100.0), 1,
                 torch.Generator().manual_seed(0))
    rows = {
        # below the crossover: individual, but a lost DR that met a PL waits
        ("lost", 0.5, 0.0, 0.02): True,
        ("lost", 0.5, 0.001, 0.02): False,
        ("pl", 0.5, 0.0, 0.02): True,
        ("dr", 0.5, 0.0, 0.02): False,
        ("pd", 0.5, 0.0, 0.02): False,
        # r_hat 1.5, nearest pool r_int 1: that pool's rule on the effective rate, whatever
        # the corrective one
        ("lost", 0.009, 0.0, 0.1): True,
        ("lost", 0.011, 0.0, 0.1): False,
        ("lost", 0.009, 0.5, 0.1): True,
        ("lost", 0.011, 0.0, 0.5): True,  # r_hat 7.5: nearer pool 10, threshold 0.1
        ("pl", 0.019, 0.0, 0.1): True,
        ("pl", 0.021, 0.0, 0.1): False,
        ("pl", 0.021, 0.0, 0.5): True,
        ("dr", 0.0, 0.0, 0.1): False,
    }
    got = policy.act(regime_obs(list(rows)))[0].tolist()
    assert got == list(rows.values())


def window_obs(rows) -> torch.Tensor:
    """Observations of the paper's columns: rows of (state, rate_effective, rate_all)."""
    return robot_obs(OBS_FIELDS, ("rate_effective", "rate_all"), rows)


def test_regime_switching_on_the_window_reads_the_papers_columns_exactly():
    from baselines import FeedbackSwitching, RegimeSwitching

    pools = {1.0: FeedbackSwitching(1e9, 0.01, 0.02), 10.0: FeedbackSwitching(1e9, 0.1, 0.2)}
    policy = RegimeSwitching(pools, crossover=0.8, switch_rate=1e9, estimate="window")
    # the paper's config, no column beyond its own: r_hat = rate_all * N / 2
    policy.reset(make_config("meanfield"), 1, torch.Generator().manual_seed(0))
    rows = {
        # r_hat 0.3, below the crossover: every lost DR and PL switches, met PLs or not
        ("lost", 0.0, 0.02): True,
        ("lost", 0.5, 0.02): True,
        ("pl", 0.5, 0.02): True,
        ("dr", 0.0, 0.02): False,
        ("pd", 0.0, 0.02): False,
        # r_hat 1.5: the r_int 1 pool's rule on the effective rate
        ("lost", 0.009, 0.1): True,
        ("lost", 0.011, 0.1): False,
        ("pl", 0.019, 0.1): True,
        ("pl", 0.021, 0.1): False,
        ("lost", 0.011, 0.5): True,  # r_hat 7.5: nearer pool 10, threshold 0.1
        ("dr", 0.0, 0.1): False,
    }
    assert policy.act(window_obs(list(rows)))[0].tolist() == list(rows.values())
    # the same observations under the memory estimate would need columns this config lacks
    with pytest.raises(ValueError, match="estimate='window'"):
        RegimeSwitching(pools, crossover=0.8).reset(make_config("meanfield"), 1)
    with pytest.raises(ValueError, match="estimate='memo': must be one of"):
        RegimeSwitching(pools, crossover=0.8, estimate="memo")


def test_regime_switching_refuses_a_config_without_its_columns_and_bad_arguments():
    from baselines import FeedbackSwitching, RegimeSwitching

    for missing in (dict(observe_corrective=True), dict(tau_memory=100.0), {}):
        with pytest.raises(ValueError, match="reads .*rate_corrective.*rate_all_memory"):
            sure_regime().reset(make_config("meanfield", **missing), 1)
    rule = FeedbackSwitching(1.0, 0.01, 0.02)
    for kwargs, message in [
        (dict(pools={}, crossover=1.0), "pools=.*non-empty"),
        (dict(pools={1.0: "rule"}, crossover=1.0), r"pools\[1.0\]=.*FeedbackSwitching"),
        (dict(pools={-1.0: rule}, crossover=1.0), "pools' r_int=-1.0 out of range"),
        (dict(pools={1.0: rule}, crossover=0.0), "crossover=0.0 out of range"),
        (dict(pools={1.0: rule}, crossover=math.nan), "crossover=nan out of range"),
        (dict(pools={1.0: rule}, crossover=1.0, switch_rate=True), "switch_rate=True"),
    ]:
        with pytest.raises(ValueError, match=message):
            RegimeSwitching(**kwargs)
    with pytest.raises(RuntimeError, match="before reset"):
        RegimeSwitching({1.0: rule}, 1.0).act(regime_obs([("lost", 0, 0, 0)]))
