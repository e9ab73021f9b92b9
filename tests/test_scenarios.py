"""Scenarios beyond the paper (issue #14): changing interaction regimes, noisy fixes,
estimated disorientation and failures.

``r_int_schedule`` makes r_int piecewise constant over the episode; ``fix_noise`` leaves
a residual error after every PL's correction; ``estimate_bias`` and ``estimate_noise``
make the robots observe an estimate of their error instead of the error; ``failure_rate``
and ``failures`` make robots fail for good. Their defaults leave the paper's scenarios
as they were; these tests check their transitions step by step, their mean-field
statistics against the closed forms they should still obey, their references and their
bad input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from scipy import stats

from baselines import OptimalFixed
from conftest import assert_same_state, codes, hand_draws, no_switch, set_robot, switch_of
from sacrifice_env import AgentState, Simulator, analytic, make_config, sacrifice_v0
from sacrifice_env.core import OBS_FIELDS
from sacrifice_env.evaluate import predict
from sacrifice_env.torchrl_env import SacrificeEnv


def _event_counts(cfg, B=1, steps=None, seed=0):
    """Events of each step (steps x B), with nobody switching."""
    sim = Simulator(cfg)
    state = sim.init(B, torch.Generator().manual_seed(seed))
    gen = torch.Generator().manual_seed(seed + 1)
    keep = torch.zeros((B, cfg.N), dtype=torch.bool)
    out = []
    for _ in range(cfg.n_steps if steps is None else steps):
        draws = sim.draw(state, gen)
        out.append(draws.ev_valid.sum(dim=1))
        sim.apply(state, keep, draws)
    return torch.stack(out)


def test_periodic_events_follow_the_schedule_step_by_step():
    # dt = 0.25 s: 2/s is half an event a step, 8/s two; the change at 0.6 s falls inside
    # step 2, whose expected count since 0 runs from 1.0 to 1.0 + 0.1 * 2 + 0.15 * 8 = 2.4
    cfg = make_config("paper_abm", dt=0.25, T=2.0, r_int_schedule=((0, 2.0), (0.6, 8.0)))
    # expected count at each step end: 0.5, 1.0, 2.4, 4.4, 6.4, 8.4, 10.4, 12.4
    assert _event_counts(cfg)[:, 0].tolist() == [0, 1, 1, 2, 2, 2, 2, 2]


def test_a_pause_in_the_schedule_has_no_events_and_keeps_the_phase():
    # 1/s: an event every 4 steps of 0.25 s; nothing in [1.1, 2.1); then the count resumes
    # from 1.1 expected events, so the next event is 0.9 s after the pause ends
    cfg = make_config("paper_abm", dt=0.25, T=4.0,
                      r_int_schedule=((0, 1.0), (1.1, 0.0), (2.1, 1.0)))
    counts = _event_counts(cfg)[:, 0]
    event_ends = [0.25 * (k + 1) for k in counts.nonzero().squeeze(1).tolist()]
    assert event_ends == [1.0, 3.0, 4.0]


@pytest.mark.parametrize("preset", ["paper_abm", "meanfield"])
def test_a_one_piece_schedule_is_the_constant_rate(preset):
    # the schedule's code path against the constant rate's: the same events (periodic) or
    # the same Poisson means to float32 (meanfield), so the same draws and states
    fields = dict(T=20.0) if preset == "paper_abm" else dict(T=200.0)
    rate = make_config(preset).r_int
    plain = make_config(preset, **fields)
    scheduled = make_config(preset, **fields, r_int_schedule=((0, rate),))
    assert torch.equal(_event_counts(plain, B=3), _event_counts(scheduled, B=3))


def test_poisson_events_per_regime_match_the_rates():
    cfg = make_config("meanfield", T=60.0, r_int_schedule=((0, 0.5), (20.0, 6.0), (45.5, 2.0)))
    counts = _event_counts(cfg, B=400).double()  # steps x swarms
    t = torch.arange(cfg.n_steps) * cfg.dt
    for (start, rate), end in zip(cfg.r_int_schedule, (20.0, 45.5, 60.0)):
        steps = (t >= start) & (t < end)
        total = counts[steps].sum().item()
        expected = rate * (end - start) * 400
        assert abs(total - expected) < 5 * math.sqrt(expected), (rate, total, expected)


def test_fixed_modes_reach_each_regimes_mean_field_steady_state():
    # eq. (2) per regime: with N_PL fixed, each DR is a two-state chain (lost at r_L,
    # corrected at k N_PL), which relaxes within about 1 / (r_L + k N_PL) <= 22 s of a
    # change; the last 150 s of each 300 s regime are compared with it
    n_pl, B = 8, 64
    cfg = make_config("meanfield", T=900.0, initial_pl=n_pl,
                      r_int_schedule=((0, 0.3), (300.0, 10.0), (600.0, 0.3)))
    sim = Simulator(cfg)
    state = sim.init(B)
    gen = torch.Generator().manual_seed(11)
    keep = torch.zeros((B, cfg.N), dtype=torch.bool)
    per_step = []
    rates_at = {}
    for k in range(cfg.n_steps):
        result = sim.step(state, keep, gen)
        per_step.append((result.code == 0).double().mean(dim=1))
        if (k + 1) * cfg.dt in (290.0, 590.0):
            rates_at[(k + 1) * cfg.dt] = sim.rates(state)[:, 0].mean().item()
    nl = torch.stack(per_step)  # steps x swarms
    for start, rate in cfg.r_int_schedule:
        late = slice(round((start + 150) / cfg.dt), round((start + 300) / cfg.dt))
        runs = nl[late].mean(dim=0).numpy()
        sem = runs.std(ddof=1) / math.sqrt(B)
        expected = float(analytic.fixed_mode_productivity(cfg.N, n_pl, cfg.r_L, rate))
        # 5 standard errors, plus 0.005 for the steps of 0.25 s
        assert abs(runs.mean() - expected) < 5 * sem + 0.005, (rate, runs.mean(), expected)
    # the windowed rate a robot observes (window 2 tau_p = 200 s, all inside one regime at
    # 290 and 590 s) is its share of the events, 2 r_int / N
    assert rates_at[290.0] == pytest.approx(2 * 0.3 / cfg.N, rel=0.1)
    assert rates_at[590.0] == pytest.approx(2 * 10.0 / cfg.N, rel=0.05)


def test_the_default_is_one_rate_and_the_first_rate_is_the_states():
    assert make_config("meanfield").r_int_schedule is None
    cfg = make_config("meanfield", r_int=1.0, r_int_schedule=((0, 0.3), (100, 10.0)))
    assert Simulator(cfg).init(2).r_int.tolist() == [0.3, 0.3]
    assert cfg.max_r_int == 10.0


def test_r_int_pieces_cut_the_schedule_to_a_span():
    cfg = make_config("meanfield", T=1000.0, r_int_schedule=((0, 0.3), (300, 10.0), (600, 0.3)))
    assert cfg.r_int_pieces() == ((0.3, 300.0), (10.0, 300.0), (0.3, 400.0))
    assert cfg.r_int_pieces(500.0) == ((10.0, 100.0), (0.3, 400.0))
    assert cfg.r_int_pieces(310.0, 320.0) == ((10.0, 10.0),)
    assert make_config("meanfield", r_int=2.0).r_int_pieces(100.0) == ((2.0, 900.0),)


def test_the_piecewise_references_reduce_to_the_constant_ones():
    N, r_L, tau_p = 30, 0.04, 100.0
    for rate in (0.3, 1.0, 10.0):
        one = analytic.analytic_optimum(N, r_L, rate, tau_p).productivity
        assert analytic.piecewise_optimum(N, r_L, tau_p, ((rate, 50.0), (rate, 950.0))) \
            == pytest.approx(float(one), rel=1e-12)
        assert analytic.piecewise_fixed_n_pl(N, r_L, ((rate, 1.0),)) \
            == int(analytic.optimal_fixed_n_pl(N, r_L, rate))
    low, high = (float(analytic.analytic_optimum(N, r_L, r, tau_p).productivity) for r in (0.3, 10.0))
    assert analytic.piecewise_optimum(N, r_L, tau_p, ((0.3, 100.0), (10.0, 300.0))) \
        == pytest.approx((100 * low + 300 * high) / 400, rel=1e-12)
    # a regime that lasts almost nothing does not move the best fixed count
    assert analytic.piecewise_fixed_n_pl(N, r_L, ((10.0, 1000.0), (0.3, 1e-6))) \
        == int(analytic.optimal_fixed_n_pl(N, r_L, 10.0))
    with pytest.raises(ValueError, match="seconds > 0"):
        analytic.piecewise_optimum(N, r_L, tau_p, ((1.0, 0.0),))


def test_optimal_fixed_under_a_schedule_beats_each_regimes_own_count():
    cfg = make_config("meanfield", r_int_schedule=((0, 0.3), (500, 10.0)))
    n = OptimalFixed().initial_pl(cfg)
    pieces = cfg.r_int_pieces()

    def weighted(n_pl):
        return sum(s * analytic.fixed_mode_productivity(cfg.N, n_pl, cfg.r_L, r) for r, s in pieces)

    for rate in (0.3, 10.0):
        own = int(analytic.optimal_fixed_n_pl(cfg.N, cfg.r_L, rate))
        assert weighted(n) >= weighted(own)
    assert weighted(n) >= max(weighted(m) for m in (n - 1, n + 1))


def test_mean_field_predictions_are_refused_under_a_schedule():
    cfg = make_config("meanfield", r_int_schedule=((0, 0.3), (500, 10.0)))
    with pytest.raises(ValueError, match="r_int_schedule"):
        predict(OptimalFixed(), cfg)


@pytest.mark.parametrize("bad, match", [
    ((), r"r_int_schedule=\(\) out of range"),
    ("0.3", r"r_int_schedule='0.3' out of range"),
    (((1.0, 0.3),), r"r_int_schedule\[0\]=\(1.0, 0.3\) out of range: the first start must be 0"),
    (((0, 0.3), (0, 1.0)), r"r_int_schedule\[1\].*each later one above"),
    (((0, 0.3), (200, 1.0), (100, 2.0)), r"r_int_schedule\[2\].*each later one above"),
    (((0, 0.3), (1000.0, 1.0)), r"r_int_schedule\[1\].*below T=1000.0"),
    (((0, -0.3),), r"r_int_schedule\[0\].*rate must be a finite float in \[0, 40000\]"),
    (((0, math.nan),), r"r_int_schedule\[0\]=\(0, nan\) out of range"),
    (((0, 1e6),), r"r_int_schedule\[0\].*events per step"),
    (((0, 0.3, 1),), r"r_int_schedule\[0\]=\(0, 0.3, 1\) out of range"),
    (((0, True),), r"r_int_schedule\[0\]=\(0, True\) out of range"),
])
def test_bad_schedules_are_rejected_naming_the_field(bad, match):
    with pytest.raises(ValueError, match=match):
        make_config("meanfield", r_int_schedule=bad)


def test_a_schedule_does_not_mix_with_other_rate_sources():
    with pytest.raises(ValueError, match="r_int_schedule or r_int_range, not both"):
        make_config("meanfield", r_int_schedule=((0, 1.0),), r_int_range=(0.1, 1.0))
    with pytest.raises(ValueError, match="well-mixed interactions only"):
        make_config("cylinder10", r_int_schedule=((0, 1.0),))
    with pytest.raises(ValueError, match="per-swarm r_int or a config with r_int_schedule"):
        Simulator(make_config("meanfield", r_int_schedule=((0, 1.0),)), r_int=[1.0, 2.0])


def test_torchrl_env_with_a_schedule_passes_check_env_specs():
    env = SacrificeEnv(batch_size=3, preset="meanfield", T=10.0,
                       r_int_schedule=((0, 0.3), (5.0, 10.0)))
    check_env_specs(env, seed=0)


def test_observed_rates_stay_below_the_bound_of_the_busiest_regime():
    cfg = make_config("paper_abm", T=4.0, r_int_schedule=((0, 1.0), (2.0, 40.0)))
    sim = Simulator(cfg)
    state = sim.init(8)
    gen = torch.Generator().manual_seed(0)
    high = sim.observation_high()
    keep = torch.zeros((8, cfg.N), dtype=torch.bool)
    seen = []
    for _ in range(cfg.n_steps):
        sim.step(state, keep, gen)
        obs = sim.observe(state)
        assert bool((obs <= high).all())
        seen.append(obs[..., OBS_FIELDS.index("rate_all")].max().item())
    assert max(seen) > 1.0 and np.isfinite(seen).all()


# --- noisy fixes -----------------------------------------------------------------------------
NL, LOST = AgentState.DR_NotLost, AgentState.DR_Lost


def _noisy(loss="poisson", collaboration="basic", fix_noise=0.5, **fields):
    base = dict(N=4, dt=1.0, T=100.0, loss=loss, r_L=0.1, interactions="poisson", r_int=1.0,
                collaboration=collaboration, tau_p=5.0, pl_dagger="deterministic")
    if loss == "deterministic":
        base.update(r_L=1 / 10.0)
    base.update(fields)
    return Simulator(make_config(None, fix_noise=fix_noise, **base))


def _with_fix(sim, draws, residuals):
    draws.fix = torch.tensor([residuals], dtype=torch.float32)
    return draws


@pytest.mark.parametrize("share, code", [(0.3, NL), (1.5, LOST)])
def test_a_noisy_fix_leaves_its_residual_as_the_error(share, code):
    sim = _noisy()
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", lost=True)
    set_robot(sim, state, 1, "PL")
    thr = float(sim.const.err_thresh[0])
    draws = _with_fix(sim, hand_draws(sim, [(1, 0)]), [share * thr, 9.0, 9.0, 9.0])
    sim.apply(state, no_switch(sim), draws)
    # only the corrected robot takes its residual; a past-threshold one stays lost
    assert codes(sim, state)[:2] == [code, AgentState.PL]
    assert float(state.err[0, 0]) == pytest.approx(share * thr)
    assert float(state.residual[0, 0]) == pytest.approx(share * thr)
    assert float(state.err[0, 1]) == 0.0 and float(state.residual[0, 2]) == 0.0
    assert int(state.age[0, 0]) == 0
    gamma = sim.observe(state)[0, 0, OBS_FIELDS.index("gamma")].item()
    assert gamma == pytest.approx(1 - math.exp(-share * thr / sim.cfg.dp0), rel=1e-6)


def test_after_a_noisy_fix_a_deterministic_dr_is_lost_sooner():
    # tau_L = 10 steps; a residual of half the threshold error leaves 5 steps: the error
    # is residual + age / 10 * err_thresh, lost once strictly above the threshold
    sim = _noisy(loss="deterministic")
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", age=30)
    set_robot(sim, state, 1, "PL")
    thr = float(sim.const.err_thresh[0])
    sim.apply(state, no_switch(sim), _with_fix(sim, hand_draws(sim, [(0, 1)]), [0.5 * thr, 0, 0, 0]))
    seen = []
    for step in range(1, 8):
        sim.apply(state, no_switch(sim), _with_fix(sim, hand_draws(sim), [0.0] * 4))
        assert float(state.err[0, 0]) == pytest.approx((0.5 + step / 10) * thr, rel=1e-6)
        seen.append(codes(sim, state)[0])
    assert seen == [NL] * 5 + [LOST] * 2


def test_switching_back_from_pl_is_exact_under_noisy_fixes():
    sim = _noisy(loss="deterministic")
    state = sim.init(1)
    set_robot(sim, state, 0, "PL")
    state.residual[0, 0] = 0.2  # left from a fix before it became a PL
    sim.apply(state, switch_of(sim, [0]), _with_fix(sim, hand_draws(sim), [0.0] * 4))
    assert float(state.residual[0, 0]) == 0.0
    assert float(state.err[0, 0]) == pytest.approx(float(sim.const.err_thresh[0]) / 10)


def test_noisy_fixes_under_drift_loss_add_the_residual_to_the_drift():
    noisy = Simulator(make_config("cylinder10", placement="identity", fix_noise=0.5))
    exact = Simulator(make_config("cylinder10", placement="identity"))
    states = [sim.init(1) for sim in (noisy, exact)]
    for sim, state in zip((noisy, exact), states):
        set_robot(sim, state, 1, "PL")
    events = [[(0, 1)]] + [[]] * 40
    for k, evs in enumerate(events):
        for sim, state in zip((noisy, exact), states):
            draws = hand_draws(sim, evs)
            if sim is noisy:
                draws = _with_fix(sim, draws, [0.07] + [0.0] * 9)
            sim.apply(state, no_switch(sim), draws)
        assert float(states[0].err[0, 0] - states[1].err[0, 0]) == pytest.approx(0.07, abs=1e-6)
        assert torch.equal(states[0].err[0, 2:], states[1].err[0, 2:])


def test_a_noisy_config_refuses_draws_without_residuals_and_changes_nothing():
    sim = _noisy()
    state = sim.init(1)
    set_robot(sim, state, 1, "PL")
    before = {f: getattr(state, f).clone() for f in ("mode", "err", "t")}
    with pytest.raises(ValueError, match="fix_noise > 0"):
        sim.apply(state, no_switch(sim), hand_draws(sim, [(0, 1)]))
    for f, value in before.items():
        assert torch.equal(getattr(state, f), value)


def test_perfect_fixes_draw_and_step_exactly_as_before():
    # fix_noise=0 draws no residual, so the generator, the draws and the states are the
    # same as a config that never heard of it; 0.5 draws the residuals after the rest
    plain = Simulator(make_config("meanfield", T=50.0, initial_pl=3))
    zero = Simulator(make_config("meanfield", T=50.0, initial_pl=3, fix_noise=0.0))
    noisy = Simulator(make_config("meanfield", T=50.0, initial_pl=3, fix_noise=0.5))
    first = [sim.draw(sim.init(4), torch.Generator().manual_seed(5)) for sim in (plain, noisy)]
    assert first[0].fix is None and first[1].fix.shape == (4, 30)
    for name in ("loss", "pd_steps", "ev_a", "ev_b", "ev_valid"):
        assert torch.equal(getattr(first[0], name), getattr(first[1], name)), name
    gens = [torch.Generator().manual_seed(5) for _ in range(2)]
    states = [sim.init(4) for sim in (plain, zero)]
    for _ in range(200):
        for sim, state, gen in zip((plain, zero), states, gens):
            draws = sim.draw(state, gen)
            assert draws.fix is None
            sim.apply(state, no_switch(sim, 4), draws)
    assert_same_state(states[0], states[1])
    assert torch.equal(gens[0].get_state(), gens[1].get_state())


def test_fix_residuals_are_half_normal_of_scale_fix_noise_dp0():
    sim = Simulator(make_config("paper_abm", T=2.0, N=3, dp0=[1.0, 2.0, 0.5], fix_noise=0.3))
    state = sim.init(2000)
    fix = sim.draw(state, torch.Generator().manual_seed(2)).fix
    for i, dp0 in enumerate((1.0, 2.0, 0.5)):
        res = stats.kstest(fix[:, i].numpy(), stats.halfnorm(scale=0.3 * dp0).cdf)
        assert res.pvalue > 1e-3, (i, res)


def test_fixed_modes_under_noisy_fixes_follow_eq_2_at_the_reduced_correction_rate():
    # meanfield (basic collaboration, memoryless loss): a fix succeeds with probability
    # q = P(residual <= err_thresh), so the corrections come at q k and eq. (2) holds with
    # q r_int. Without that factor the prediction would be 0.231 against q's 0.177.
    n_pl, B, noise = 8, 64, 0.5
    cfg = make_config("meanfield", T=600.0, initial_pl=n_pl, fix_noise=noise)
    sim = Simulator(cfg)
    state = sim.init(B)
    gen = torch.Generator().manual_seed(3)
    keep = no_switch(sim, B)
    nl = torch.stack([(sim.step(state, keep, gen).code == 0).double().mean(dim=1)
                      for _ in range(cfg.n_steps)])
    runs = nl[round(300 / cfg.dt):].mean(dim=0).numpy()  # the last 300 s
    q = analytic.fix_success_probability(noise, cfg.gamma_thresh)
    expected = float(analytic.fixed_mode_productivity(cfg.N, n_pl, cfg.r_L, q * cfg.r_int))
    sem = runs.std(ddof=1) / math.sqrt(B)
    assert abs(runs.mean() - expected) < 5 * sem + 0.005, (runs.mean(), expected)
    assert float(analytic.fix_success_probability(0.0, cfg.gamma_thresh)) == 1.0


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, 100.5, True, "0.1", None])
def test_bad_fix_noise_is_rejected_naming_the_field(bad):
    with pytest.raises(ValueError, match=r"fix_noise=.* out of range: must be a finite float in \[0, 100\]"):
        make_config("meanfield", fix_noise=bad)


def test_torchrl_env_with_noisy_fixes_passes_check_env_specs():
    check_env_specs(SacrificeEnv(batch_size=3, preset="paper_abm", T=0.5, fix_noise=0.3), seed=0)


# --- estimated disorientation ----------------------------------------------------------------
GAMMA, LOST_COL = OBS_FIELDS.index("gamma"), OBS_FIELDS.index("lost")


def test_the_observation_reads_the_estimate_and_the_state_the_truth():
    sim = _noisy(loss="deterministic", fix_noise=0.0, estimate_bias=0.5)
    state = sim.init(1, torch.Generator().manual_seed(0))
    thr = float(sim.const.err_thresh[0])
    for i, (mode, err, m) in enumerate([("DR", 0.3, 2.0), ("DR", 0.3, 4.0),
                                        ("PL_dagger", 0.9, 3.0), ("PL", 0.0, 5.0)]):
        set_robot(sim, state, i, mode, err=err * thr)
        state.drift_factor[0, i] = m
    obs = sim.observe(state)[0]
    # robot 0 believes 0.6 of the threshold, robot 1 1.2: lost in its own eyes only
    assert obs[:, LOST_COL].tolist() == [0.0, 1.0, 0.0, 0.0]
    assert codes(sim, state) == [NL, NL, AgentState.PL_dagger, AgentState.PL]
    for i, believed in enumerate([0.6 * thr, 1.2 * thr, 2.7 * thr, 0.0]):
        assert obs[i, GAMMA].item() == pytest.approx(1 - math.exp(-believed / sim.cfg.dp0), rel=1e-6)
    assert sim.gamma(state)[0, 1].item() == pytest.approx(1 - math.exp(-0.3 * thr), rel=1e-6)


def test_measurement_noise_is_the_steps_and_the_estimate_is_never_negative():
    sim = _noisy(loss="deterministic", fix_noise=0.0, estimate_noise=0.1)
    state = sim.init(1)
    thr = float(sim.const.err_thresh[0])
    set_robot(sim, state, 0, "DR", age=3)  # 0.3 of the threshold after this step's growth: 0.4
    set_robot(sim, state, 1, "DR", age=0)
    draws = hand_draws(sim)
    draws.estimate = torch.tensor([[0.7 * thr, -0.5, 0.0, 0.0]])
    sim.apply(state, no_switch(sim), draws)
    obs = sim.observe(state)[0]
    assert obs[0, LOST_COL].item() == 1.0 and codes(sim, state)[0] == NL  # 0.4 + 0.7 > 1
    assert obs[0, GAMMA].item() == pytest.approx(1 - math.exp(-1.1 * thr), rel=1e-5)
    assert obs[1, GAMMA].item() == 0.0  # 0.1 thr - 0.5 m, clipped at zero


def test_a_biased_estimate_misses_or_invents_a_loss_as_the_lognormal_says():
    # deterministic loss, bias only: at age a (steps) a DR believes it is lost iff
    # m a / tau_L > 1, so P = P(m > tau_L / a) = 1 - Phi(ln(tau_L / a) / sigma)
    sigma, B = 0.4, 3000
    sim = _noisy(loss="deterministic", fix_noise=0.0, estimate_bias=sigma)
    state = sim.init(B, torch.Generator().manual_seed(8))
    ages = torch.tensor([5.0, 8.0, 12.0, 20.0])  # tau_L = 10 steps
    state.age[:] = ages
    state.err[:] = ages / 10.0 * sim.const.err_thresh
    believed = sim.observe(state)[..., LOST_COL].mean(dim=0)
    for a, share in zip(ages.tolist(), believed.tolist()):
        p = 1 - stats.norm.cdf(math.log(10.0 / a) / sigma)
        assert abs(share - p) < 5 * math.sqrt(p * (1 - p) / B) + 1e-9, (a, share, p)
    factors = torch.log(state.drift_factor).flatten().numpy()
    assert stats.kstest(factors, stats.norm(scale=sigma).cdf).pvalue > 1e-3


def test_a_biased_estimate_changes_the_observations_only():
    # with a bias and no noise the steps draw exactly as before (the factors are drawn at
    # reset, last): under one action plan the true states stay identical
    plain = Simulator(make_config("meanfield", T=100.0, initial_pl=4))
    biased = Simulator(make_config("meanfield", T=100.0, initial_pl=4, estimate_bias=0.8))
    gens = [torch.Generator().manual_seed(1) for _ in range(2)]
    states = [sim.init(8, g) for sim, g in zip((plain, biased), gens)]
    plan = torch.rand((200, 8, 30), generator=torch.Generator().manual_seed(2)) < 0.02
    gens = [torch.Generator().manual_seed(3) for _ in range(2)]
    differed = False
    for k in range(200):
        for sim, state, gen in zip((plain, biased), states, gens):
            sim.step(state, plan[k], gen)
        for name in ("mode", "err", "age", "productive", "window_sum"):
            assert torch.equal(getattr(states[0], name), getattr(states[1], name)), name
        a, b = plain.observe(states[0]), biased.observe(states[1])
        others = [i for i in range(len(OBS_FIELDS)) if i not in (GAMMA, LOST_COL)]
        assert torch.equal(a[..., others], b[..., others])
        differed |= not torch.equal(a[..., GAMMA], b[..., GAMMA])
    assert differed


def test_no_estimate_fields_draw_nothing_and_observe_the_truth():
    cfg = make_config("meanfield", T=50.0)
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(0)
    before = gen.get_state()
    state = sim.init(3, gen)
    assert torch.equal(gen.get_state(), before) and (state.drift_factor == 1).all()
    draws = sim.draw(state, gen)
    assert draws.estimate is None
    with pytest.raises(ValueError, match="estimate_bias draw at every reset: pass a generator"):
        Simulator(make_config("meanfield", estimate_bias=0.1)).init(2)
    noisy = Simulator(make_config("meanfield", estimate_noise=0.1))
    with pytest.raises(ValueError, match="estimate_noise > 0"):
        noisy.apply(noisy.init(1), no_switch(noisy), hand_draws(noisy))


@pytest.mark.parametrize("name", ["estimate_bias", "estimate_noise"])
@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, 10.5, True, "0.1"])
def test_bad_estimate_fields_are_rejected_naming_the_field(name, bad):
    with pytest.raises(ValueError, match=name + r"=.* out of range: must be a finite float in \[0, 10\]"):
        make_config("meanfield", **{name: bad})


def test_torchrl_env_with_estimated_disorientation_passes_check_env_specs():
    check_env_specs(SacrificeEnv(batch_size=3, preset="meanfield", T=5.0, estimate_bias=0.5,
                                 estimate_noise=0.2), seed=0)


# --- failures --------------------------------------------------------------------------------
def _failing(**fields):
    base = dict(N=4, dt=1.0, T=100.0, loss="poisson", r_L=0.1, interactions="poisson",
                r_int=1.0, collaboration="basic", tau_p=5.0, pl_dagger="deterministic")
    base.update(fields)
    return Simulator(make_config(None, **base))


def _fail_draws(sim, events=(), u=1.0):
    draws = hand_draws(sim, events)
    if sim.cfg.failure_rate > 0:
        draws.fail = torch.full((1, sim.cfg.N), float(u))
    return draws


def test_a_scheduled_failure_falls_at_the_end_of_its_step():
    sim = _failing(failures=((2.5, 1),))  # the step from 2 to 3 s reaches 2.5 s
    state = sim.init(1)
    seen = []
    for _ in range(4):
        result = sim.apply(state, no_switch(sim), _fail_draws(sim))
        seen.append(bool(state.failed[0, 1]))
    assert seen == [False, False, True, True]
    # from then on the team reward counts it as unproductive: 3 of 4 working
    assert float(result.reward[0, 0]) == pytest.approx(3 / 4 * sim.cfg.dt / sim.cfg.T)
    assert codes(sim, state)[1] == NL  # its state is kept; only its work stops
    assert int(state.productive[0, 1]) == 2


def test_a_failed_pl_corrects_no_one_and_meets_no_one():
    sim = _failing(failures=((1.0, 1),))
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", lost=True)
    set_robot(sim, state, 1, "PL")
    sim.apply(state, no_switch(sim), _fail_draws(sim))  # robot 1 fails here
    sim.apply(state, no_switch(sim), _fail_draws(sim, [(0, 1), (0, 2)]))
    assert codes(sim, state)[:2] == [LOST, AgentState.PL]
    # only the event with robot 2 counts, for robots 0 and 2
    assert state.window_sum[0, 0].tolist() == [1, 0, 1, 0]


def test_a_failed_robot_ignores_its_action_and_may_not_switch():
    sim = _failing(failures=((1.0, 0),))
    state = sim.init(1)
    set_robot(sim, state, 0, "DR", lost=True)
    sim.apply(state, no_switch(sim), _fail_draws(sim))
    assert sim.action_mask(state)[0, :2].tolist() == [[1, 0], [1, 1]]
    sim.apply(state, switch_of(sim, [0, 1]), _fail_draws(sim))
    assert codes(sim, state)[:2] == [LOST, AgentState.PL_dagger]


def test_random_failures_are_memoryless_at_their_rate():
    rate, B = 0.01, 500
    cfg = make_config("meanfield", T=200.0, initial_pl=10, failure_rate=rate)
    sim = Simulator(cfg)
    state = sim.init(B)
    gen = torch.Generator().manual_seed(4)
    keep = no_switch(sim, B)
    alive_at = {}
    previous = state.failed.clone()
    for k in range(cfg.n_steps):
        sim.step(state, keep, gen)
        assert bool((state.failed >= previous).all())  # for good
        previous = state.failed.clone()
        if (k + 1) * cfg.dt in (50.0, 100.0, 200.0):
            alive_at[(k + 1) * cfg.dt] = (~state.failed).double()
    for t, alive in alive_at.items():
        p = math.exp(-rate * t)
        n = alive.numel()
        assert abs(alive.mean().item() - p) < 5 * math.sqrt(p * (1 - p) / n), (t, alive.mean(), p)
    # PLs and DRs fail alike
    pl, dr = alive_at[200.0][:, :10].mean().item(), alive_at[200.0][:, 10:].mean().item()
    assert abs(pl - dr) < 5 * math.sqrt(0.135 * 0.865 * (1 / (10 * B) + 1 / (20 * B)))


def test_the_pettingzoo_env_terminates_and_removes_a_failed_agent():
    env = sacrifice_v0.parallel_env(preset="meanfield", T=25.0, failures=((1.0, 3),))
    obs, infos = env.reset(seed=0)
    assert infos["robot_3"]["failed"] is False
    keep = {a: 0 for a in env.agents}
    for _ in range(3):
        obs, rew, term, trunc, infos = env.step(keep)
        assert "robot_3" in obs and not term["robot_3"]
    obs, rew, term, trunc, infos = env.step(keep)  # the step to 1 s
    assert term["robot_3"] and infos["robot_3"]["failed"] is True
    assert sum(term.values()) == 1 and "robot_3" in rew
    assert "robot_3" not in env.agents and len(env.agents) == 29
    obs, rew, term, trunc, infos = env.step({a: 0 for a in env.agents})
    assert "robot_3" not in obs and set(obs) == set(env.agents)
    with pytest.raises(ValueError, match="unknown agent|no action"):
        env.step({a: 0 for a in env.agents[1:]})


def test_the_torchrl_env_terminates_failed_robots_and_swarms():
    env = SacrificeEnv(batch_size=2, preset="paper_abm", T=0.5, N=3,
                       failures=((0.1, 0), (0.1, 1), (0.2, 2)))
    check_env_specs(env, seed=0)
    td = env.rollout(12, break_when_any_done=False)
    failed = td["next", "agents", "terminated"][..., 0]  # (B, steps, N)
    assert failed[:, 4].tolist() == [[True, True, False]] * 2  # 0.1 s is 5 steps of 0.02
    assert failed[:, 9].all() and not failed[:, 8, :, ].all(dim=-1).any()
    assert td["next", "terminated"][:, 9].all() and not td["next", "terminated"][:, 8].any()
    mask = td["next", "agents", "action_mask"]
    assert not mask[:, 5, 0, 1].any()


@pytest.mark.parametrize("field, bad, match", [
    ("failure_rate", -1.0, r"failure_rate=-1.0 out of range: must be a finite float in \[0, 1000\]"),
    ("failure_rate", math.nan, r"failure_rate=nan out of range"),
    ("failures", "x", r"failures='x' out of range: must be a sequence of \(time, robot\) pairs"),
    ("failures", ((0.0, 1),), r"failures\[0\]=\(0.0, 1\) out of range: must be .* 0 < time <= T"),
    ("failures", ((2000.0, 1),), r"failures\[0\]=\(2000.0, 1\) out of range.*T=1000.0"),
    ("failures", ((1.0, 30),), r"failures\[0\]=\(1.0, 30\) out of range: the robot must be an int in \[0, 29\]"),
    ("failures", ((1.0, 1.5),), r"the robot must be an int"),
    ("failures", ((1.0, 2), (5.0, 2)), r"a robot fails at most once"),
    ("failures", ((1.0,),), r"failures\[0\]=\(1.0,\) out of range"),
])
def test_bad_failure_fields_are_rejected_naming_the_field(field, bad, match):
    with pytest.raises(ValueError, match=match):
        make_config("meanfield", **{field: bad})


def test_a_failure_config_refuses_draws_without_failure_uniforms():
    sim = _failing(failure_rate=0.1)
    state = sim.init(1)
    before = state.t.clone()
    with pytest.raises(ValueError, match="failure_rate > 0"):
        sim.apply(state, no_switch(sim), hand_draws(sim))
    assert torch.equal(state.t, before)


def test_the_evaluation_counts_a_failed_robot_as_unproductive():
    from baselines import FixedModes
    from sacrifice_env.evaluate import evaluate

    cfg = make_config("meanfield", T=400.0, N=5, initial_pl=1,
                      failures=tuple((100.0, i) for i in range(5)))
    res = evaluate(FixedModes(1), cfg, 8, seed=0)
    assert (res.steady == 0.0).all()  # everyone failed at 100 s, before the last half
    assert (res.episode > 0.0).all() and (res.episode <= 0.25 * 4 / 5 + 1e-12).all()
    assert (res.nl_fraction[round(100 / cfg.dt):] == 0.0).all()


def test_torchrls_pettingzoo_wrapper_masks_a_failed_agent():
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import MarlGroupMapType

    env = PettingZooWrapper(
        sacrifice_v0.parallel_env(preset="paper_abm", T=0.3, N=4, failures=((0.1, 2),)),
        group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, return_state=True, use_mask=True)
    check_env_specs(env, seed=0)
    td = env.rollout(8)  # stops at the first done: the failure
    mask = td["next", "agents", "mask"]  # (steps, N): the live agents
    assert td.shape == (5,)  # 0.1 s is the 5th step of 0.02 s
    assert mask[:4].all() and mask[4].tolist() == [True, True, False, True]
    assert td["next", "agents", "terminated"][4, :, 0].tolist() == [False, False, True, False]


def test_the_renderings_mark_failed_robots():
    fields = dict(preset="meanfield", T=25.0, N=6, failures=((1.0, 0), (1.0, 3)))
    env = sacrifice_v0.parallel_env(render_mode="ansi", **fields)
    env.reset(seed=0)
    before = env.render()
    assert "failed=  0" in before and "x" not in before.split()[2]  # "t=", "0.00s", robots
    for _ in range(6):  # past 1 s at dt = 0.25
        env.step({a: 0 for a in env.agents})
    line = env.render()
    chars = line.split()[2]
    assert chars[0] == chars[3] == "x" and "x" not in chars[1:3] + chars[4:]
    assert "failed=  2" in line
    # the productivity of the line counts a failed robot as unproductive
    working = sum(c == "n" for c in chars)
    assert f"Pi/N={working / 6:.3f}" in line
    # without failures the line is as before: no count of them
    plain = sacrifice_v0.parallel_env(render_mode="ansi", preset="meanfield", T=25.0, N=6)
    plain.reset(seed=0)
    assert "failed" not in plain.render()
    # the frame draws them in grey
    frames = sacrifice_v0.parallel_env(render_mode="rgb_array", **fields)
    frames.reset(seed=0)
    for _ in range(6):
        frames.step({a: 0 for a in frames.agents})
    image = frames.render()
    grey = np.all(image == np.array([0x9E, 0x9E, 0x9E], dtype=np.uint8), axis=-1)
    assert grey.sum() > 100
