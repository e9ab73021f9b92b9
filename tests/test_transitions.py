"""One test per rule of the model, from hand-built states and hand-built draws.

A step is ``sim.apply(state, switch, draws)``; ``hand_draws`` fixes exactly which pairs
interact and whether the Poisson loss fires, so each test sees only the rule it is about.
The order of one step (core module docstring): switching, error growth, interactions,
PL_dagger -> PL, productivity of the new state.
"""

from __future__ import annotations

import math
from collections import Counter
from fractions import Fraction

import pytest
import torch

from conftest import codes, hand_draws, no_switch, set_robot, snapshot, switch_of
from sacrifice_env import OBS_FIELDS, AgentState, Simulator, make_config
from sacrifice_env.core import DR, PL, PL_DAGGER

NL, LOST, PD, PLS = (AgentState.DR_NotLost, AgentState.DR_Lost, AgentState.PL_dagger,
                     AgentState.PL)
GAMMA = OBS_FIELDS.index("gamma")


def make_sim(**overrides) -> Simulator:
    fields = dict(N=4, dt=1.0, T=100.0, loss="poisson", r_L=0.1, interactions="poisson",
                  r_int=1.0, collaboration="basic", tau_p=5.0, pl_dagger="deterministic")
    if "tau_L" in overrides:
        del fields["r_L"]
    fields.update(overrides)
    return Simulator(make_config(None, **fields))


def observed(sim, state, name: str) -> list[float]:
    """One observation field of every robot of swarm 0."""
    return sim.observe(state)[0, :, OBS_FIELDS.index(name)].tolist()


def window_counts(sim, state, window: float) -> tuple[list[int], list[int]]:
    """Interactions (all, effective) in the window, read back from the observed rates,
    which divide the count by the time the window covers so far."""
    covered = min(int(state.t[0]) * sim.cfg.dt, window)
    return tuple([round(r * covered) for r in observed(sim, state, name)]
                 for name in ("rate_all", "rate_effective"))


def thresh(sim, i=0) -> float:
    return float(sim.const.err_thresh[i])


# --- corrections ----------------------------------------------------------------------------
@pytest.mark.parametrize("collaboration", ["basic", "smart"])
@pytest.mark.parametrize("loss", ["poisson", "deterministic"])
@pytest.mark.parametrize("event", [(0, 1), (1, 0)])
def test_lost_dr_meeting_pl_is_corrected(collaboration, loss, event):
    sim = make_sim(collaboration=collaboration, loss=loss, tau_L=10.0)
    state = sim.init(1)
    if loss == "poisson":
        set_robot(sim, state, 0, "DR", lost=True, age=30)
    else:
        set_robot(sim, state, 0, "DR", age=30)
    set_robot(sim, state, 1, "PL")
    assert codes(sim, state)[:2] == [LOST, PLS]
    result = sim.apply(state, no_switch(sim), hand_draws(sim, [event]))
    assert codes(sim, state)[:2] == [NL, PLS]
    assert float(state.err[0, 0]) == 0.0 and float(sim.gamma(state)[0, 0]) == 0.0
    assert int(state.age[0, 0]) == 0
    assert int(state.productive[0, 0]) == 1  # productive again at the end of this step
    # robots 0, 2, 3 are now not lost: the team reward counts the corrected one
    assert float(result.reward[0, 0]) == pytest.approx(3 / 4 * sim.cfg.dt / sim.cfg.T)


@pytest.mark.parametrize("loss", ["poisson", "deterministic"])
def test_not_lost_dr_meeting_pl_is_corrected_only_under_smart(loss):
    for collaboration in ("basic", "smart"):
        sim = make_sim(collaboration=collaboration, loss=loss, tau_L=10.0)
        state = sim.init(1)
        set_robot(sim, state, 0, "DR", age=3)
        set_robot(sim, state, 1, "PL")
        sim.apply(state, no_switch(sim), hand_draws(sim, [(0, 1)]))
        assert codes(sim, state)[0] == NL
        if collaboration == "smart":
            assert int(state.age[0, 0]) == 0 and float(state.err[0, 0]) == 0.0
        else:
            assert int(state.age[0, 0]) == 4
            if loss == "deterministic":
                # the error kept growing: 4 of the 10 steps to the threshold
                assert float(state.err[0, 0]) == pytest.approx(0.4 * thresh(sim), rel=1e-6)


@pytest.mark.parametrize("collaboration", ["basic", "smart"])
def test_pl_dagger_meeting_a_dr_corrects_nothing(collaboration):
    sim = make_sim(collaboration=collaboration, loss="deterministic", tau_L=10.0)
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", age=20)  # lost
    set_robot(sim, state, 1, "PL_dagger", err=0.1)
    set_robot(sim, state, 2, "DR", age=2)  # not lost
    set_robot(sim, state, 3, "PL_dagger", err=0.2)
    sim.apply(state, no_switch(sim), hand_draws(sim, [(0, 1), (3, 2)]))
    assert codes(sim, state) == [LOST, PD, NL, PD]
    assert state.age[0].tolist()[::2] == [21, 3]
    assert state.err[0, 1].item() == pytest.approx(0.1) and state.err[0, 3].item() == pytest.approx(0.2)


@pytest.mark.parametrize("collaboration", ["basic", "smart"])
def test_dr_meeting_dr_corrects_nothing(collaboration):
    sim = make_sim(collaboration=collaboration, loss="deterministic", tau_L=10.0)
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", age=20)
    set_robot(sim, state, 1, "DR", age=5)
    sim.apply(state, no_switch(sim), hand_draws(sim, [(0, 1)]))
    assert codes(sim, state)[:2] == [LOST, NL] and state.age[0, :2].tolist() == [21, 6]


# --- PL_dagger --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "dt, tau_p",
    [("1.0", "5.0"), ("1.0", "4.5"), ("0.1", "0.3"), ("0.02", "10.0"), ("1.0", "0.5"),
     ("0.25", "0.6"), ("0.5", "1.0")],
)
def test_deterministic_pl_dagger_lasts_tau_p(dt, tau_p):
    # the first step end at or after tau_p, computed exactly from the decimal inputs
    n = max(1, math.ceil(Fraction(tau_p) / Fraction(dt)))
    assert (n - 1) * Fraction(dt) < Fraction(tau_p) <= n * Fraction(dt)
    # r_int = 0: no interaction; the robot's own clock is all there is
    sim = make_sim(dt=float(dt), T=(n + 5) * float(dt), tau_p=float(tau_p), r_int=0.0)
    state = sim.init(1)
    gen = torch.Generator().manual_seed(0)
    sim.step(state, switch_of(sim, [0]), gen)
    seen = [codes(sim, state)[0]]
    progress = [float(sim.observe(state)[0, 0, OBS_FIELDS.index("pl_dagger_progress")])]
    while seen[-1] != PLS:
        sim.step(state, no_switch(sim), gen)
        seen.append(codes(sim, state)[0])
        progress.append(float(sim.observe(state)[0, 0, OBS_FIELDS.index("pl_dagger_progress")]))
    # PL_dagger from the switch at t = 0 until t = n dt, when it becomes PL
    assert seen == [PD] * (n - 1) + [PLS]
    # the observed progress is the time spent over tau_p
    expected = [min(1.0, (j + 1) * float(dt) / float(tau_p)) for j in range(n - 1)]
    assert progress[:-1] == pytest.approx(expected, rel=1e-6)


def test_exponential_pl_dagger_uses_its_drawn_length():
    sim = make_sim(pl_dagger="exponential", tau_p=3.0)
    state = sim.init(1)
    draws = hand_draws(sim, [], pd_steps=torch.tensor([[7, 2, 1, 1]]))
    sim.apply(state, switch_of(sim, [0, 1]), draws)
    steps_to_pl = {0: None, 1: None}
    for t in range(1, 10):
        for i in (0, 1):
            if steps_to_pl[i] is None and codes(sim, state)[i] == PLS:
                steps_to_pl[i] = t
        sim.apply(state, no_switch(sim), hand_draws(sim, [], pd_steps=99))
    assert steps_to_pl == {0: 7, 1: 2}


@pytest.mark.parametrize("lost", [False, True])
def test_dr_that_switches_enters_pl_dagger_with_gamma_frozen(lost):
    sim = make_sim(loss="deterministic", tau_L=10.0, tau_p=4.0, dp0=[1.0, 1.3, 1.0, 1.0])
    state = sim.init(1)
    set_robot(sim, state, 1, "DR", age=15 if lost else 7)
    err = float(state.err[0, 1])
    gamma = float(sim.gamma(state)[0, 1])
    assert gamma == pytest.approx(1 - math.exp(-err / 1.3), rel=1e-6)
    sim.apply(state, switch_of(sim, [1]), hand_draws(sim, []))
    for _ in range(3):
        assert codes(sim, state)[1] == PD
        assert float(state.err[0, 1]) == err
        assert float(sim.observe(state)[0, 1, GAMMA]) == gamma
        sim.apply(state, no_switch(sim), hand_draws(sim, []))
    assert codes(sim, state)[1] == PLS and float(state.err[0, 1]) == 0.0


def test_pl_dagger_ignores_its_switch_action():
    sim = make_sim(tau_p=3.0)
    a = sim.init(1)
    set_robot(sim, a, 0, "PL_dagger", err=0.3, pd_needed=3, pd_elapsed=0)
    b = a.clone()
    for t in range(1, 4):
        # pd_steps=99 would show if the switch restarted the PL_dagger
        sim.apply(a, switch_of(sim, [0]), hand_draws(sim, [], pd_steps=99))
        sim.apply(b, no_switch(sim), hand_draws(sim, [], pd_steps=99))
        assert snapshot(a).keys() == snapshot(b).keys()
        for k, v in snapshot(a).items():
            assert torch.equal(v, snapshot(b)[k]), f"step {t}: {k}"
        assert int(a.pd_needed[0, 0]) == 3
    assert codes(sim, a)[0] == PLS


def test_action_mask_marks_only_pl_dagger():
    sim = make_sim()
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", lost=True)
    set_robot(sim, state, 1, "PL_dagger")
    set_robot(sim, state, 2, "PL")
    assert sim.action_mask(state)[0].tolist() == [[1, 1], [1, 0], [1, 1], [1, 1]]


# --- switching out of PL ----------------------------------------------------------------------
def test_pl_that_switches_becomes_dr_with_zero_error():
    for loss in ("poisson", "deterministic"):
        sim = make_sim(loss=loss, tau_L=10.0)
        state = sim.init(1)
        set_robot(sim, state, 0, "PL", age=10**4)  # a stale age from its days as a DR
        sim.apply(state, switch_of(sim, [0]), hand_draws(sim, [], loss_u=1.0))
        assert codes(sim, state)[0] == NL
        assert int(state.age[0, 0]) == 1  # one step since the switch
        if loss == "poisson":
            assert float(state.err[0, 0]) == 0.0
        else:
            assert float(state.err[0, 0]) == pytest.approx(thresh(sim) / 10, rel=1e-6)


def test_switching_back_from_pl_restarts_the_loss_clock():
    # a DR switches two steps before it would be lost, and comes back as a fresh DR
    sim = make_sim(loss="deterministic", tau_L=5.0, tau_p=2.0)
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", age=3)
    sim.apply(state, switch_of(sim, [0]), hand_draws(sim, []))
    sim.apply(state, no_switch(sim), hand_draws(sim, []))
    assert codes(sim, state)[0] == PLS
    sim.apply(state, switch_of(sim, [0]), hand_draws(sim, []))
    history = [codes(sim, state)[0]]
    for _ in range(5):
        sim.apply(state, no_switch(sim), hand_draws(sim, []))
        history.append(codes(sim, state)[0])
    assert history == [NL] * 5 + [LOST]


# --- deterministic loss -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "tau_L, dt, dp0, gamma_thresh",
    [
        pytest.param(3.46, 0.02, 1.0, 0.4, id="paper_abm"),
        pytest.param(2.5, 0.5, [1.0, 0.5, 2.0], 0.4, id="per_agent_dp0"),
        pytest.param(7.5, 0.25, 1.0, 0.9, id="high_threshold"),
        pytest.param(20.5, 0.5, [1.0, 1.3, 1.5], 0.4, id="formation3_dp0"),
    ],
)
def test_deterministic_loss_crosses_exactly_tau_L_after_a_correction(tau_L, dt, dp0,
                                                                      gamma_thresh):
    N = len(dp0) + 1 if isinstance(dp0, list) else 3
    dp0 = dp0 + [1.0] if isinstance(dp0, list) else dp0
    sim = make_sim(N=N, dt=dt, T=2000 * dt, loss="deterministic", tau_L=tau_L,
                   collaboration="smart", gamma_thresh=gamma_thresh, dp0=dp0,
                   initial_pl=[N - 1])
    n = round(Fraction(str(tau_L)) / Fraction(str(dt)))
    assert n * Fraction(str(dt)) == Fraction(str(tau_L))  # dt divides tau_L exactly
    state = sim.init(1)
    drs = range(N - 1)

    def run_until_correction_then_check(correct_at: int):
        for age in range(1, n + 2):
            sim.apply(state, no_switch(sim), hand_draws(sim, []))
            expected = NL if age <= n else LOST
            got = codes(sim, state)[: N - 1]
            assert got == [expected] * (N - 1), f"age {age} (tau_L = {n} steps): {got}"
        for _ in range(correct_at):
            sim.apply(state, no_switch(sim), hand_draws(sim, []))
        # the PL corrects every DR at once (smart collaboration)
        sim.apply(state, no_switch(sim), hand_draws(sim, [(i, N - 1) for i in drs]))
        assert codes(sim, state)[: N - 1] == [NL] * (N - 1)

    run_until_correction_then_check(correct_at=0)  # from t = 0, error zero
    run_until_correction_then_check(correct_at=3)  # from a correction by the PL
    run_until_correction_then_check(correct_at=0)


# --- Poisson loss ------------------------------------------------------------------------------
def test_poisson_loss_fires_only_on_not_lost_drs_and_keeps_the_lost_error():
    sim = make_sim(loss="poisson")
    state = sim.init(1)
    set_robot(sim, state, 1, "DR", lost=True)
    set_robot(sim, state, 2, "PL_dagger", err=0.05)
    set_robot(sim, state, 3, "PL")
    lost_err = float(state.err[0, 1])
    sim.apply(state, no_switch(sim), hand_draws(sim, [], loss_u=1.0))
    assert codes(sim, state) == [NL, LOST, PD, PLS]
    sim.apply(state, no_switch(sim), hand_draws(sim, [], loss_u=0.0))  # the loss fires for all
    assert codes(sim, state) == [LOST, LOST, PD, PLS]
    assert float(state.err[0, 1]) == lost_err
    assert float(state.err[0, 2]) == pytest.approx(0.05) and float(state.err[0, 3]) == 0.0


# --- order within a step ------------------------------------------------------------------------
def test_interactions_see_this_steps_switches_and_error_growth():
    sim = make_sim(N=6, loss="deterministic", tau_L=10.0, collaboration="basic")
    state = sim.init(1)
    set_robot(sim, state, 0, "PL")  # switches to DR this step, so it corrects no one
    set_robot(sim, state, 1, "DR", age=20)  # lost
    set_robot(sim, state, 2, "DR", age=20)  # lost, switches to PL_dagger: not corrected
    set_robot(sim, state, 3, "PL")
    set_robot(sim, state, 4, "DR", age=10)  # at the threshold: lost after this step's growth
    set_robot(sim, state, 5, "PL")
    err2 = float(state.err[0, 2])
    draws = hand_draws(sim, [(0, 1), (2, 3), (4, 5)])
    sim.apply(state, switch_of(sim, [0, 2]), draws)
    assert codes(sim, state) == [NL, LOST, PD, PLS, NL, PLS]
    assert float(state.err[0, 2]) == err2
    assert int(state.age[0, 4]) == 0  # corrected, which basic collaboration does only if lost


def test_several_events_in_one_step_all_apply():
    sim = make_sim(N=5, loss="poisson", collaboration="basic")
    state = sim.init(1)
    for i in (0, 1, 2):
        set_robot(sim, state, i, "DR", lost=True)
    set_robot(sim, state, 3, "PL")
    set_robot(sim, state, 4, "PL")
    events = [(0, 3), (4, 1), (3, 2), (0, 4), (0, 3)]
    sim.apply(state, no_switch(sim), hand_draws(sim, events))
    assert codes(sim, state) == [NL, NL, NL, PLS, PLS]
    expected = Counter(i for e in events for i in e)
    counts = [expected[i] for i in range(5)]
    assert window_counts(sim, state, sim.cfg.window) == (counts, counts)


def test_invalid_events_are_ignored():
    sim = make_sim(loss="poisson")
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", lost=True)
    set_robot(sim, state, 1, "PL")
    draws = hand_draws(sim, [(0, 1), (2, 3)])
    draws.ev_valid[:] = False
    sim.apply(state, no_switch(sim), draws)
    assert codes(sim, state)[:2] == [LOST, PLS]
    assert observed(sim, state, "rate_all") == [0.0] * 4


# --- interaction windows ----------------------------------------------------------------------
SCRIPT = [[(0, 1)], [(0, 1), (0, 2)], [], [(1, 2)], [(2, 0), (2, 1), (2, 0)], [], [], [(1, 0)],
          [], [], []]


@pytest.mark.parametrize(
    "dt, window, tau_p",
    [(1.0, 3.0, 5.0), (0.5, 1.5, 5.0), (1.0, None, 1.5), (1.0, 1.0, 5.0)],
)
def test_windowed_rate_is_count_over_elapsed_window(dt, window, tau_p):
    sim = make_sim(N=3, dt=dt, T=100 * dt, tau_window=window, tau_p=tau_p)
    window = 2 * tau_p if window is None else window
    state = sim.init(1)
    assert observed(sim, state, "rate_all") == [0.0, 0.0, 0.0]
    per_step = [Counter(i for e in evs for i in e) for evs in SCRIPT]
    for t, events in enumerate(SCRIPT, start=1):
        sim.apply(state, no_switch(sim), hand_draws(sim, events))
        span = min(t * dt, window)  # the time the window covers so far
        first = t - round(span / dt)  # steps first+1 .. t are in the window
        expected = [sum(per_step[s][i] for s in range(first, t)) / span for i in range(3)]
        assert observed(sim, state, "rate_all") == pytest.approx(expected, rel=1e-6), f"t={t}"
        # DRs only: nothing is effective
        assert observed(sim, state, "rate_effective") == [0.0, 0.0, 0.0]
    assert observed(sim, state, "rate_all") == [0.0, 0.0, 0.0]  # old events slid out


def test_effective_interactions_are_dr_with_pl_or_pl_dagger_counted_for_both():
    sim = make_sim(N=6, tau_window=10.0)
    state = sim.init(1)
    set_robot(sim, state, 1, "DR", lost=True)
    set_robot(sim, state, 2, "PL")
    set_robot(sim, state, 3, "PL_dagger")
    set_robot(sim, state, 4, "PL")
    set_robot(sim, state, 5, "PL_dagger")
    pairs = {(0, 1): False, (0, 2): True, (3, 1): True, (2, 3): False, (2, 4): False,
             (3, 5): False, (5, 0): True}
    for pair, effective in pairs.items():
        before_all, before_eff = window_counts(sim, state, 10.0)
        sim.apply(state, no_switch(sim), hand_draws(sim, [pair]))
        after_all, after_eff = window_counts(sim, state, 10.0)
        assert [x - y for x, y in zip(after_all, before_all)] == [int(i in pair) for i in range(6)]
        assert [x - y for x, y in zip(after_eff, before_eff)] == [
            int(effective and i in pair) for i in range(6)
        ], pair


# --- interaction schedules --------------------------------------------------------------------
@pytest.mark.parametrize(
    "rate, dt",
    [("r_int=3", "1"), ("r_int=0.5", "1"), ("tau_int=3", "1"), ("r_int=10", "0.02"),
     ("r_int=2.5", "0.4"), ("tau_int=0.7", "0.1")],
)
def test_periodic_schedule_has_floor_t_r_int_events_by_time_t(rate, dt):
    name, value = rate.split("=")
    r_int = Fraction(value) if name == "r_int" else 1 / Fraction(value)
    sim = Simulator(make_config(None, N=5, dt=float(dt), T=300 * float(dt),
                                interactions="periodic", **{name: float(value)}))
    B = 3
    state = sim.init(B)
    gen = torch.Generator().manual_seed(0)
    total = torch.zeros(B, dtype=torch.int64)
    for t in range(1, 301):
        draws = sim.draw(state, gen)
        total += draws.ev_valid.sum(dim=1)
        assert bool((draws.ev_a != draws.ev_b)[draws.ev_valid].all())
        sim.apply(state, no_switch(sim, B), draws)
        expected = math.floor(t * Fraction(dt) * r_int)
        assert total.tolist() == [expected] * B, f"t = {t} steps"


def test_well_mixed_events_join_uniform_pairs_of_distinct_robots():
    sim = Simulator(make_config(None, N=4, dt=1.0, T=10.0, interactions="poisson", r_int=5.0))
    state = sim.init(4000)
    draws = sim.draw(state, torch.Generator().manual_seed(1))
    a, b = draws.ev_a[draws.ev_valid], draws.ev_b[draws.ev_valid]
    n = a.numel()
    assert bool((a != b).all())
    pairs = Counter(tuple(sorted(p)) for p in zip(a.tolist(), b.tolist()))
    assert len(pairs) == 6
    # each unordered pair has probability 1/6; 5 standard errors of a binomial frequency
    tol = 5 * math.sqrt((1 / 6) * (5 / 6) / n)
    for pair, count in pairs.items():
        assert abs(count / n - 1 / 6) < tol, pair


def test_poisson_schedule_has_r_int_dt_events_per_step_on_average():
    sim = Simulator(make_config(None, N=4, dt=0.5, T=10.0, interactions="poisson", r_int=3.0))
    counts = sim.draw(sim.init(20000), torch.Generator().manual_seed(2)).ev_valid.sum(1).double()
    lam = 1.5
    # mean and variance of a Poisson(1.5) count, within 5 standard errors
    assert abs(counts.mean().item() - lam) < 5 * math.sqrt(lam / counts.numel())
    assert abs(counts.var().item() - lam) < 5 * math.sqrt((lam + 2 * lam**2) / counts.numel())


# --- rewards ----------------------------------------------------------------------------------
@pytest.mark.parametrize("reward", ["team", "individual"])
def test_reward_is_productivity_times_dt_over_T(reward):
    sim = make_sim(N=5, dt=0.5, T=20.0, reward=reward, loss="poisson")
    state = sim.init(1)
    set_robot(sim, state, 1, "DR", lost=True)
    set_robot(sim, state, 2, "PL_dagger")
    set_robot(sim, state, 3, "PL")
    result = sim.apply(state, no_switch(sim), hand_draws(sim, [], loss_u=1.0))
    assert codes(sim, state) == [NL, LOST, PD, PLS, NL]
    step = 0.5 / 20.0
    if reward == "team":
        expected = [2 / 5 * step] * 5
    else:
        expected = [step, 0.0, 0.0, 0.0, step]
    assert result.reward[0].tolist() == pytest.approx(expected, rel=1e-6)
    assert state.productive[0].tolist() == [1, 0, 0, 0, 1]


def test_truncation_after_T_over_dt_steps():
    sim = make_sim(dt=0.25, T=2.0)
    state = sim.init(2)
    flags = [bool(sim.apply(state, no_switch(sim, 2), hand_draws(sim, [], B=2)).truncated.all())
             for _ in range(8)]
    assert flags == [False] * 7 + [True]


def test_mode_encoding_matches_agent_state():
    sim = make_sim()
    state = sim.init(1)
    state.mode[0] = torch.tensor([DR, DR, PL_DAGGER, PL])
    set_robot(sim, state, 1, "DR", lost=True)
    assert codes(sim, state) == [NL, LOST, PD, PLS]


def test_gamma_stays_below_one_however_long_a_dr_goes_uncorrected():
    # paper_abm without any PL: nobody is ever corrected during the 200 s episode
    sim = Simulator(make_config("paper_abm", N=2))
    state = sim.init(1)
    gen = torch.Generator().manual_seed(0)
    for t in range(sim.cfg.n_steps):
        sim.step(state, no_switch(sim), gen)
        gamma = sim.gamma(state)
        assert bool((gamma < 1.0).all()), f"gamma == 1 at t = {(t + 1) * sim.cfg.dt:.2f} s"
