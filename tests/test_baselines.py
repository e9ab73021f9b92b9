"""The baseline policies: their rules on hand-built observations and on the batched core, on
the PettingZoo env, their bad input, and (slow) their steady states against the mean field.

The policies see only observations, so the rule tests build observation tensors by hand
(columns by name from OBS_FIELDS) and the behavioural tests step the core with
``policy.act(sim.observe(state))``, reading the robots' AgentState codes to judge them.
"""

from __future__ import annotations

import math
import re
import textwrap
import warnings

import numpy as np
import pytest
import torch

import baselines
from baselines import (
    FeedbackSwitching,
    BASELINES,
    AdaptiveSwitching,
    FixedModes,
    IndividualSwitching,
    OnGrid,
    OptimalFixed,
    Policy,
    pettingzoo_actions,
    with_initial_pl,
)
from sacrifice_env import OBS_DIM, OBS_FIELDS, AgentState, Simulator, make_config
from sacrifice_env import analytic as an
from sacrifice_env.evaluate import evaluate
from sacrifice_env.sacrifice_v0 import parallel_env

NOT_LOST, LOST, PL_DAGGER, PL = (int(s) for s in AgentState)
COL = {name: i for i, name in enumerate(OBS_FIELDS)}
R_L, TAU_P = 0.04, 100.0  # the meanfield preset's


def hand_obs(codes, B: int = 1, rate_all: float = 0.0, rate_effective: float = 0.0):
    """(B, N, OBS_DIM) observations of robots in the AgentStates ``codes`` (the same in every
    swarm), with the given windowed rates; the other columns at plausible values."""
    codes = torch.as_tensor(codes)
    obs = torch.zeros((B, len(codes), OBS_DIM), dtype=torch.float32)
    obs[..., COL["gamma"]] = torch.where(codes == LOST, 0.6, 0.1)
    obs[..., COL["lost"]] = (codes == LOST).float()
    obs[..., COL["mode_DR"]] = ((codes == NOT_LOST) | (codes == LOST)).float()
    obs[..., COL["mode_PL_dagger"]] = (codes == PL_DAGGER).float()
    obs[..., COL["mode_PL"]] = (codes == PL).float()
    obs[..., COL["pl_dagger_progress"]] = torch.where(codes == PL_DAGGER, 0.5, 0.0)
    obs[..., COL["rate_all"]] = rate_all
    obs[..., COL["rate_effective"]] = rate_effective
    obs[..., COL["time_fraction"]] = 0.5
    return obs


def ready(policy: Policy, cfg=None, B: int = 1, seed: int = 0) -> Policy:
    policy.reset(cfg or make_config("meanfield"), B, torch.Generator().manual_seed(seed))
    return policy


def run_core(policy: Policy, cfg, B: int, seed: int = 0):
    """Step B swarms through a whole episode under ``policy``; yields, per step, the codes
    before, the actions and the codes after."""
    cfg = with_initial_pl(policy, cfg)
    sim = Simulator(cfg)
    state = sim.init(B)
    gen = torch.Generator().manual_seed(seed)
    policy.reset(cfg, B, torch.Generator().manual_seed(seed + 1))
    code = sim.agent_state(state)
    for _ in range(cfg.n_steps):
        action = policy.act(sim.observe(state, code))
        assert action.dtype == torch.bool and action.shape == (B, cfg.N)
        after = sim.step(state, action, gen).code
        yield code, action, after
        code = after


ALL_STATES = [NOT_LOST, LOST, PL_DAGGER, PL] * 10  # ten robots in each state


# --- the registry ---------------------------------------------------------------------------
def test_baselines_dict_names_each_class_by_its_name():
    assert list(BASELINES) == ["fixed", "optimal_fixed", "individual", "adaptive", "feedback"]
    for key, cls in BASELINES.items():
        assert issubclass(cls, Policy) and cls.name == key


# --- fixed modes and optimal fixed ----------------------------------------------------------
@pytest.mark.parametrize("preset", ["paper_abm", "meanfield"])
@pytest.mark.parametrize("policy", [FixedModes(0), FixedModes(4), OptimalFixed()], ids=repr)
def test_fixed_modes_never_change_the_pl_count(preset, policy):
    cfg = make_config(preset, T=25.0)
    n_pl = policy.initial_pl(cfg)
    steps = 0
    for before, action, after in run_core(policy, cfg, B=8):
        assert not action.any()
        for code in (before, after):
            assert ((code == PL).sum(1) == n_pl).all()
            assert (code[:, :n_pl] == PL).all()  # the same robots, 0 .. n_pl - 1
            assert not (code == PL_DAGGER).any()
        steps += 1
    assert steps == cfg.n_steps


@pytest.mark.parametrize("N", [2, 3, 10, 30, 100])
@pytest.mark.parametrize("r_L", [0.04, 1 / 3.46])
@pytest.mark.parametrize("r_int", [0.01, 0.3, 1.0, 3.0, 10.0, 1000.0])
def test_optimal_fixed_takes_the_best_integer_of_eq2(N, r_L, r_int):
    cfg = make_config("meanfield", N=N, r_L=r_L, r_int=r_int)
    n_pl = OptimalFixed().initial_pl(cfg)
    assert isinstance(n_pl, int) and 1 <= n_pl <= N - 1
    candidates = np.arange(1, N)
    brute = an.fixed_mode_productivity(N, candidates, r_L, r_int)
    assert an.fixed_mode_productivity(N, n_pl, r_L, r_int) == pytest.approx(brute.max(), rel=1e-12)
    # near eq. 3's continuous optimum, not just any integer with a close value
    assert abs(n_pl - N * an.optimal_pl_fraction(N, r_L, r_int)) < 1 or n_pl in (1, N - 1)


# --- individual switching -------------------------------------------------------------------
@pytest.mark.parametrize(
    "preset, fields",
    [("paper_abm", dict(T=15.0, initial_pl=3)), ("meanfield", dict(T=100.0, initial_pl=3))],
)
def test_individual_switching_never_stays_lost_or_pl(preset, fields):
    cfg = make_config(preset, **fields)
    seen = dict.fromkeys((LOST, PL, NOT_LOST), 0)
    for before, action, after in run_core(IndividualSwitching(), cfg, B=8):
        assert torch.equal(action, (before == LOST) | (before == PL))
        was_lost, was_pl, was_ok = before == LOST, before == PL, before == NOT_LOST
        # a lost DR is re-localizing one step later (or, with a one-step exponential
        # PL_dagger, already a PL); a deterministic PL_dagger of tau_p lasts many steps
        landed = (PL_DAGGER,) if cfg.pl_dagger == "deterministic" else (PL_DAGGER, PL)
        assert torch.isin(after[was_lost], torch.tensor(landed)).all()
        # a PL is a DR one step later (lost again at once only by a Poisson loss event)
        back = (NOT_LOST,) if cfg.loss == "deterministic" else (NOT_LOST, LOST)
        assert torch.isin(after[was_pl], torch.tensor(back)).all()
        assert torch.isin(after[was_ok], torch.tensor([NOT_LOST, LOST])).all()
        for code in seen:
            seen[code] += int((before == code).sum())
    assert all(n > 0 for n in seen.values()), seen  # every rule was exercised


def test_individual_switching_rule_on_hand_built_observations():
    action = IndividualSwitching().act(hand_obs(ALL_STATES, B=3, rate_all=5.0))
    codes = torch.tensor(ALL_STATES).expand(3, -1)
    assert torch.equal(action, (codes == LOST) | (codes == PL))


# --- adaptive switching ---------------------------------------------------------------------
def test_adaptive_with_a_huge_rate_never_switches():
    cfg = make_config("meanfield")
    policy = ready(AdaptiveSwitching(alpha=1.0), cfg)
    p = -math.expm1(-1.0 / 1e9 * cfg.dt)
    assert p < 1e-6
    obs = hand_obs(ALL_STATES, B=1000, rate_all=1e9, rate_effective=1e9)
    draws = 10 * obs.shape[0] * 20  # 10 calls x 1000 swarms x 20 lost or PL robots
    assert draws * p < 1e-3  # so a single switch would be a failure
    for _ in range(10):
        assert not policy.act(obs).any()


@pytest.mark.parametrize("rate", ["all", "effective"])
def test_adaptive_with_zero_rate_always_switches(rate):
    policy = ready(AdaptiveSwitching(alpha=0.01, rate=rate))
    obs = hand_obs(ALL_STATES, B=500, rate_all=0.0, rate_effective=0.0)
    codes = torch.tensor(ALL_STATES).expand(500, -1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # r_hat = 0 without division warnings
        for _ in range(5):
            assert torch.equal(policy.act(obs), (codes == LOST) | (codes == PL))


def test_adaptive_warmup_keeps_modes_until_the_window_fills_or_a_rate_is_seen():
    cfg = make_config("meanfield")  # window 2 tau_p = 200 s of a 1000 s episode
    codes = torch.tensor(ALL_STATES).expand(200, -1)
    eligible = (codes == LOST) | (codes == PL)
    early = hand_obs(ALL_STATES, B=200, rate_all=0.0)
    early[..., COL["time_fraction"]] = 0.1  # t = 100 s < 200 s
    assert not ready(AdaptiveSwitching(alpha=0.01), cfg).act(early).any()
    # literal rule: no estimate reads as r_hat = 0, switch now
    assert torch.equal(ready(AdaptiveSwitching(alpha=0.01, warmup=False), cfg).act(early), eligible)
    filled = early.clone()
    filled[..., COL["time_fraction"]] = 0.2  # t = 200 s: the window is full
    assert torch.equal(ready(AdaptiveSwitching(alpha=0.01), cfg).act(filled), eligible)
    seen = early.clone()
    seen[..., COL["rate_all"]] = 1e-9  # one interaction seen: the rule applies, p ~ 1
    assert torch.equal(ready(AdaptiveSwitching(alpha=1.0), cfg).act(seen), eligible)
    # "pl": only the PLs wait for an estimate; lost DRs switch at once
    only_lost = ready(AdaptiveSwitching(alpha=0.01, warmup="pl"), cfg).act(early)
    assert torch.equal(only_lost, codes == LOST)


@pytest.mark.parametrize("warmup, kept", [(True, True), ("pl", True), (False, False)])
def test_adaptive_initial_pls_survive_the_first_step_only_with_warmup(warmup, kept):
    # paper_abm at a high rate: with the warm-up, PLs that meet nobody in the first step
    # keep their role; taken literally, r_hat = 0 at t = 0 sends every PL back to work
    cfg = make_config("paper_abm", r_int=10.0, initial_pl=10)
    sim = Simulator(cfg)
    state = sim.init(16)
    policy = ready(AdaptiveSwitching(alpha=1.0, warmup=warmup), cfg, B=16)
    sim.step(state, policy.act(sim.observe(state)), torch.Generator().manual_seed(0))
    n_pl = int((sim.agent_state(state) == PL).sum())
    assert (n_pl == 16 * 10) if kept else (n_pl == 0)


@pytest.mark.parametrize("rate", ["all", "effective"])
@pytest.mark.parametrize("alpha, r_hat", [(1.0, 0.5), (0.01, 0.01)])
def test_adaptive_switch_frequency_is_one_minus_exp(rate, alpha, r_hat):
    cfg = make_config("meanfield")  # dt = 0.25 s
    policy = ready(AdaptiveSwitching(alpha=alpha, rate=rate), cfg)
    # the other column is 0, which would mean "always switch" if it were the one read
    rates = dict(rate_all=r_hat, rate_effective=0.0)
    if rate == "effective":
        rates = dict(rate_all=0.0, rate_effective=r_hat)
    obs = hand_obs(ALL_STATES, B=2000, **rates)
    codes = torch.tensor(ALL_STATES).expand(2000, -1)
    p = -math.expm1(-alpha / r_hat * cfg.dt)
    assert 0.05 < p < 0.5  # a frequency the test can tell from 0, 1 and a wrong rate
    action = policy.act(obs)
    assert not action[(codes == NOT_LOST) | (codes == PL_DAGGER)].any()
    for code in (LOST, PL):
        switched = action[codes == code].double()
        se = math.sqrt(p * (1 - p) / switched.numel())
        assert abs(switched.mean().item() - p) < 5 * se, (code, switched.mean().item(), p)


@pytest.mark.parametrize("rate", ["all", "effective"])
def test_adaptive_reads_only_its_rate_column(rate):
    policy = ready(AdaptiveSwitching(alpha=1.0, rate=rate))
    codes = torch.tensor(ALL_STATES).expand(100, -1)
    eligible = (codes == LOST) | (codes == PL)
    mine_zero = hand_obs(ALL_STATES, B=100, **{f"rate_{rate}": 0.0,
                                                 f"rate_{_other(rate)}": 1e9})
    mine_huge = hand_obs(ALL_STATES, B=100, **{f"rate_{rate}": 1e9,
                                                 f"rate_{_other(rate)}": 0.0})
    assert torch.equal(policy.act(mine_zero), eligible)
    assert not policy.act(mine_huge).any()


def _other(rate):
    return "effective" if rate == "all" else "all"


def test_adaptive_randomness_comes_from_its_generator_only():
    obs = hand_obs(ALL_STATES, B=50, rate_all=2.0, rate_effective=2.0)

    def actions(seed, global_seed):
        torch.manual_seed(global_seed)
        policy = ready(AdaptiveSwitching(alpha=1.0), seed=seed)
        torch.manual_seed(global_seed + 100)
        return [policy.act(obs) for _ in range(5)]

    a = actions(seed=7, global_seed=0)
    assert all(torch.equal(x, y) for x, y in zip(a, actions(seed=7, global_seed=1)))
    assert not all(torch.equal(x, y) for x, y in zip(a, actions(seed=8, global_seed=0)))
    # without a generator it makes its own: torch's global generator is never drawn from
    policy = AdaptiveSwitching(alpha=1.0)
    before = torch.get_rng_state()
    policy.reset(make_config("meanfield"), 50)
    for _ in range(5):
        policy.act(obs)
    assert torch.equal(torch.get_rng_state(), before)


def test_adaptive_before_reset_says_so():
    with pytest.raises(RuntimeError, match="reset"):
        AdaptiveSwitching(alpha=1.0).act(hand_obs(ALL_STATES))


def test_adaptive_on_the_core_switches_only_lost_drs_and_pls():
    cfg = make_config("paper_abm", T=10.0, tau_p=1.0, r_int=3.0)
    switched = dict.fromkeys((LOST, PL), 0)
    for before, action, _ in run_core(AdaptiveSwitching(alpha=1.0), cfg, B=8):
        assert not action[(before == NOT_LOST) | (before == PL_DAGGER)].any()
        for code in switched:
            switched[code] += int(action[before == code].sum())
    assert all(n > 0 for n in switched.values()), switched


# --- on the PettingZoo env ------------------------------------------------------------------
POLICIES = [
    FixedModes(2),
    OptimalFixed(),
    IndividualSwitching(),
    AdaptiveSwitching(alpha=1.0),
    AdaptiveSwitching(alpha=1.0, rate="effective"),
    FeedbackSwitching(switch_rate=1.0, dr_below=0.3, pl_below=0.2),
]
ENV_FIELDS = dict(preset="paper_abm", N=6, T=15.0, tau_p=2.0, r_int=2.0)


@pytest.mark.parametrize("policy", POLICIES, ids=repr)
def test_every_baseline_runs_a_pettingzoo_episode(policy):
    fields = dict(ENV_FIELDS)
    preset = fields.pop("preset")
    initial_pl = policy.initial_pl(make_config(preset, **fields))
    if initial_pl is not None:
        fields["initial_pl"] = initial_pl
    env = parallel_env(preset=preset, dict_observations=True, **fields)  # for the mask
    policy.reset(env.config, 1, torch.Generator().manual_seed(0))
    obs, infos = env.reset(seed=0)
    steps, masked, switches = 0, 0, 0
    while env.agents:
        actions = pettingzoo_actions(policy, obs, env.agents)
        assert list(actions) == env.agents
        for agent, a in actions.items():
            assert type(a) is int and env.action_space(agent).contains(a)
            if obs[agent]["action_mask"][1] == 0:
                masked += 1
                assert a == 0, f"{agent} asks to switch in PL_dagger at step {steps}"
        switches += sum(actions.values())
        obs, rewards, terms, truncs, infos = env.step(actions)
        if initial_pl is not None:
            n_pl = sum(info["state"] == PL for info in infos.values())
            assert n_pl == initial_pl
        steps += 1
    assert steps == env.config.n_steps
    if initial_pl is None:
        assert masked > 0 and switches > 0  # the mask check was exercised
    else:
        assert switches == 0


def test_the_package_docstring_examples_run():
    namespace: dict = {}
    for block in re.findall(r"::\n\n((?:    .*\n|\n)+)", baselines.__doc__):
        exec(textwrap.dedent(block), namespace)  # the second block goes on from the first
    assert 0.0 < namespace["episode_return"] <= 1.0
    assert namespace["code"].shape == (64, 30)


# --- bad input ------------------------------------------------------------------------------
@pytest.mark.parametrize("n_pl", [-1, 31, 1.5, True, None])
def test_bad_n_pl(n_pl):
    cfg = make_config("meanfield")  # N = 30
    with pytest.raises(ValueError, match="n_pl"):
        FixedModes(n_pl).initial_pl(cfg)


def test_n_pl_may_be_every_robot():
    assert FixedModes(30).initial_pl(make_config("meanfield")) == 30


@pytest.mark.parametrize("alpha", [0, 0.0, -1, float("nan"), float("inf"), True, "1", None])
def test_bad_alpha(alpha):
    with pytest.raises(ValueError, match="alpha"):
        AdaptiveSwitching(alpha=alpha)


@pytest.mark.parametrize("rate", ["x", "All", None, 1])
def test_bad_rate(rate):
    with pytest.raises(ValueError, match="rate"):
        AdaptiveSwitching(alpha=1.0, rate=rate)


@pytest.mark.parametrize("shape", [(30, OBS_DIM), (1, 30, OBS_DIM - 1)])
def test_bad_observation_shape(shape):
    with pytest.raises(ValueError, match="obs"):
        IndividualSwitching().act(torch.zeros(shape))


# --- steady states against the mean field (slow) --------------------------------------------
def fixed_in_steps(N, n_pl, r_int, dt):
    """Eq. 2's chain in steps of dt: a DR is lost with p = 1 - exp(-r_L dt), then (same
    step) meets one of the PLs with q = 1 - exp(-k n_pl dt); the stationary NL share."""
    p = -math.expm1(-R_L * dt)
    q = -math.expm1(-float(an.pair_rate(N, r_int)) * n_pl * dt)
    return (N - n_pl) / N * q / (q + p * (1 - q))


# The meanfield preset (N=30, r_L=0.04, dt=0.25 s), 400 swarms, T=1000 s; the steady state is
# the time average over the second half, which starts 26-190 relaxation times
# 1/(r_L + k N_PL) (19, 2.6, 15, 5.6 s at the four points) after t = 0. As in test_statistics,
# eq. 2 is exact in continuous time for PLs that never switch, and the discretization bias is
# +0.5 % (fixed_in_steps vs eq. 2, about r_L dt / 2) at all four points. Measured SE (seeds
# 0-3): 0.48-0.51 %, 0.04 %, 0.33-0.36 %, 0.08-0.09 % of the value at the four points in
# order, so 4 SE + bias = 2.5 %, 0.7 %, 1.9 %, 0.9 % < 3 % (measured errors: -0.3 % to +0.9 %,
# +0.5 %, -0.2 % to +0.4 %, +0.4 % to +0.5 %). The step-exact value is also checked to 4 SE
# (measured within 1.9 SE), which resolves errors of ~0.2 % at the two r_int=10 points.
@pytest.mark.slow
@pytest.mark.parametrize(
    "policy, r_int",
    [(FixedModes(5), 1.0), (FixedModes(15), 10.0), (OptimalFixed(), 1.0), (OptimalFixed(), 10.0)],
    ids=["fixed5-r_int1", "fixed15-r_int10", "optimal-r_int1", "optimal-r_int10"],
)
def test_fixed_baselines_match_eq2(policy, r_int):
    cfg = make_config("meanfield", r_int=r_int, T=1000.0)
    n_pl = policy.initial_pl(cfg)
    assert cfg.T / 2 > 10 / -an.fixed_mode_eigenvalue(cfg.N, n_pl, R_L, r_int)  # burn-in
    theory = an.fixed_mode_productivity(cfg.N, n_pl, R_L, r_int)
    steady = evaluate(policy, cfg, runs=400, seed=0).steady
    sim, se = steady.mean(), steady.std(ddof=1) / math.sqrt(len(steady))
    assert se < 0.006 * theory  # the budget above holds
    assert sim == pytest.approx(theory, rel=0.03), (sim, se, theory)
    assert abs(sim - fixed_in_steps(cfg.N, n_pl, r_int, cfg.dt)) < 4 * se


# Individual switching (no PL ever corrects anyone) is eq. 6 exactly in continuous time. In
# steps of dt the policy sees a loss at the end of its step and switches in the next, a PL
# switches back one step after it appears, and PL_dagger lasts m = ceil(X / dt) steps; a cycle
# is G + m steps with G ~ Geometric(p), p = 1 - exp(-r_L dt), so the step-exact value is
# (E[G] - 1) / (E[G] + E[m]) = 0.1986 against eq. 6's 0.2: -0.7 %. Measured SE (400 swarms,
# T=1500 s, seeds 0-3): 0.39-0.42 %, so 4 SE + bias = 2.4 % < 3 % (measured errors: -1.2 % to
# +0.1 %); the step-exact value is checked to 4 SE (measured within 1.9 SE).
@pytest.mark.slow
def test_individual_switching_matches_eq6():
    cfg = make_config("meanfield", T=1500.0)
    theory = an.individual_switching_productivity(R_L, TAU_P)
    steady = evaluate(IndividualSwitching(), cfg, runs=400, seed=0).steady
    sim, se = steady.mean(), steady.std(ddof=1) / math.sqrt(len(steady))
    assert se < 0.005 * theory
    assert sim == pytest.approx(theory, rel=0.03), (sim, se, theory)
    e_g = 1 / -math.expm1(-R_L * cfg.dt)
    e_m = 1 / -math.expm1(-cfg.dt / TAU_P)
    assert abs(sim - (e_g - 1) / (e_g + e_m)) < 4 * se


# --- a baseline on a learned policy's decision grid -------------------------------------------
def test_on_grid_acts_only_every_k_calls_and_a_reset_restarts_the_grid():
    obs = hand_obs([LOST, PL, NOT_LOST])
    policy = ready(OnGrid(IndividualSwitching(), 3))
    acted = [policy.act(obs)[0].tolist() for _ in range(7)]
    assert acted == [[True, True, False] if k % 3 == 0 else [False, False, False] for k in range(7)]
    ready(policy)
    assert policy.act(obs)[0].tolist() == [True, True, False]
    assert policy.name == "individual_grid" and OnGrid(FixedModes(4), 2, "x").name == "x"


def test_on_grid_keeps_the_wrapped_policys_initial_pls_and_observation_needs():
    cfg = make_config("meanfield", r_int=3.0)
    assert OnGrid(OptimalFixed(), 8).initial_pl(cfg) == OptimalFixed().initial_pl(cfg)
    assert OnGrid(FixedModes(2), 8).reads_observation is False
    assert OnGrid(IndividualSwitching(), 8).reads_observation is True


@pytest.mark.parametrize("every", [0, -1, 2.0, True, "8"])
def test_on_grid_refuses_a_grid_that_is_not_a_positive_whole_number_of_steps(every):
    with pytest.raises(ValueError, match=r"every=.* out of range: must be an int >= 1"):
        OnGrid(IndividualSwitching(), every)


def test_eq6_with_a_decision_interval_adds_it_to_the_cycle():
    assert an.individual_switching_productivity(R_L, TAU_P, decision_every=0.0) == \
        an.individual_switching_productivity(R_L, TAU_P)
    # 1/r_L = 25 s of work in a cycle of 25 + 100 + 25 s
    assert an.individual_switching_productivity(R_L, TAU_P, decision_every=25.0) == \
        pytest.approx(25 / 150, rel=1e-12)
    for bad in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="decision_every=.* out of range"):
            an.individual_switching_productivity(R_L, TAU_P, decision_every=bad)


# On a grid of k steps the lost robot waits for the next decision, and so does a new PL: on
# top of the every-step cycle (test_individual_switching_matches_eq6), k - 1 steps on average
# at a phase that the random cycle lengths make uniform over the grid, so the step-exact
# value is (E[G] - 1) / (E[G] + E[m] + k - 1). With k = 40 (10 s) it is 0.1843 against
# 0.1986 every step, 18 SE apart; eq. 6 + wait in continuous time (a wait of k dt, not
# (k - 1) dt) is 0.1852, 0.5 % above it. r_int = 1e-3 leaves the PLs, each there for about
# 5 s, next to nobody to correct. Measured (400 swarms, T=1500 s): SE 0.00079 and 0.00077,
# the mean 1.2 and 0.06 SE below the step-exact value (seeds 0 and 1).
@pytest.mark.slow
def test_individual_switching_on_a_decision_grid_matches_eq6_with_the_wait():
    cfg = make_config("meanfield", T=1500.0, r_int=1e-3)
    k = 40
    steady = evaluate(OnGrid(IndividualSwitching(), k), cfg, runs=400, seed=0).steady
    sim, se = steady.mean(), steady.std(ddof=1) / math.sqrt(len(steady))
    theory = an.individual_switching_productivity(R_L, TAU_P, decision_every=k * cfg.dt)
    assert sim == pytest.approx(theory, rel=0.03), (sim, se, theory)
    e_g = 1 / -math.expm1(-R_L * cfg.dt)
    e_m = 1 / -math.expm1(-cfg.dt / TAU_P)
    assert abs(sim - (e_g - 1) / (e_g + e_m + k - 1)) < 4 * se, (sim, se)
    every_step = (e_g - 1) / (e_g + e_m)
    assert every_step - sim > 6 * se


def test_adaptive_warmup_must_be_a_bool():
    with pytest.raises(ValueError, match="warmup"):
        AdaptiveSwitching(alpha=1.0, warmup="yes")


# --- the feedback rule ------------------------------------------------------------------------
def test_feedback_switches_only_lost_drs_and_pls_below_their_thresholds():
    policy = ready(FeedbackSwitching(switch_rate=1e9, dr_below=0.05, pl_below=0.02), B=1)
    codes = [NOT_LOST, LOST, PL_DAGGER, PL]
    for rate, expect in [(0.0, [False, True, False, True]), (0.03, [False, True, False, False]),
                         (0.05, [False, False, False, False])]:
        act = policy.act(hand_obs(codes, rate_effective=rate))[0].tolist()
        assert act == expect, (rate, act)
    # rate_all is not read
    assert policy.act(hand_obs(codes, rate_all=9.0, rate_effective=0.0))[0].tolist() == \
        [False, True, False, True]


@pytest.mark.parametrize("switch_rate", [0.05, 0.5])
def test_feedback_switch_frequency_is_one_minus_exp(switch_rate):
    cfg = make_config("meanfield")
    policy = ready(FeedbackSwitching(switch_rate, math.inf, math.inf), cfg, B=2000, seed=3)
    obs = hand_obs([LOST, PL], B=2000)
    freq = torch.stack([policy.act(obs) for _ in range(20)]).double().mean().item()
    p = -math.expm1(-switch_rate * cfg.dt)
    assert abs(freq - p) < 5 * math.sqrt(p * (1 - p) / (2000 * 2 * 20))


def test_feedback_with_open_thresholds_and_a_huge_rate_is_individual_switching():
    obs = hand_obs(ALL_STATES, B=3, rate_effective=0.7)
    fb = ready(FeedbackSwitching(1e9, math.inf, math.inf), B=3)
    assert torch.equal(fb.act(obs), IndividualSwitching().act(obs))


@pytest.mark.parametrize("kw, field", [
    (dict(switch_rate=0.0, dr_below=1.0, pl_below=1.0), "switch_rate"),
    (dict(switch_rate=math.inf, dr_below=1.0, pl_below=1.0), "switch_rate"),
    (dict(switch_rate=1.0, dr_below=-1.0, pl_below=1.0), "dr_below"),
    (dict(switch_rate=1.0, dr_below=1.0, pl_below=math.nan), "pl_below"),
    (dict(switch_rate=1.0, dr_below=True, pl_below=1.0), "dr_below"),
])
def test_feedback_bad_parameters_name_the_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}="):
        FeedbackSwitching(**kw)


def test_feedback_search_without_interactions_picks_fast_unconditional_switching():
    # with nobody to meet, the effective rate is always 0: the best rule switches a lost DR
    # and a PL as fast as the grid allows, and any threshold above 0 lets it
    from baselines.feedback import SWITCH_RATES, search

    cfg = make_config("meanfield", N=4, T=100.0, r_int=0.0, r_L=0.5, tau_p=2.0)
    found = search(cfg, runs=2, top=4, confirm_runs=8)
    assert found.policy.switch_rate == max(SWITCH_RATES)
    assert found.policy.dr_below > 0 and found.policy.pl_below > 0
    assert found.candidates == len(SWITCH_RATES) * 19 ** 2
    # scored on whole episodes (section 6's measure) the same rule wins
    whole = search(cfg, runs=2, top=4, confirm_runs=8, metric="episode")
    assert whole.metric == "episode" and whole.policy.switch_rate == max(SWITCH_RATES)
    with pytest.raises(ValueError, match="metric='last' unknown"):
        search(cfg, metric="last")


def test_feedback_search_all_scores_a_rule_by_its_worst_ratio_over_the_scenarios():
    from baselines.feedback import search, search_all

    alone = make_config("meanfield", N=4, T=100.0, r_int=0.0, r_L=0.5, tau_p=2.0)
    meeting = make_config("meanfield", N=4, T=100.0, r_int=2.0, r_L=0.5, tau_p=2.0)
    grid = dict(runs=2, switch_rates=(0.3, 4.0), counts=(0.0, 2, math.inf))
    # one scenario twice, scaled by 1 and 2: the worst ratio is half the mean, so the same
    # rule wins with half of search's score
    one = search(alone, top=4, confirm_runs=8, **grid)
    twice = search_all([alone, alone], [1.0, 2.0], top=4, confirm_runs=8, **grid)
    assert repr(twice.policy) == repr(one.policy) and twice.score == one.score / 2
    # with one rule confirmed, its score is the lower of its two confirmation means (seed
    # 1001) over their scales, measured here on its own
    found = search_all([alone, meeting], [0.5, 0.25], top=1, confirm_runs=8, **grid)
    p = found.policy
    ratios = [float(evaluate(FeedbackSwitching(p.switch_rate, p.dr_below, p.pl_below), cfg, 8,
                             seed=1001).steady.mean()) / scale
              for cfg, scale in ((alone, 0.5), (meeting, 0.25))]
    assert found.score == pytest.approx(min(ratios), rel=1e-6)
    assert found.candidates == 2 * 3 ** 2


@pytest.mark.parametrize("cfgs, scales, message", [
    ([], [], r"^cfgs=\[\] out of range"),
    (["cfg"], [1.0, 2.0], "^scales has 2 entries: must have one per config"),
    (["cfg"], [0.0], "^scales entry 0.0 out of range: must be a finite float > 0"),
    (["cfg"], [math.nan], "^scales entry nan out of range"),
    (["cfg"], [True], "^scales entry True out of range"),
])
def test_feedback_search_all_refuses_bad_scenarios_before_simulating(cfgs, scales, message):
    from baselines.feedback import search_all

    cfg = make_config("meanfield", N=4, T=100.0)
    with pytest.raises(ValueError, match=message):
        search_all([cfg if c == "cfg" else c for c in cfgs], scales)


# --- two rules in one swarm -----------------------------------------------------------------
class _Never(Policy):
    def act(self, obs):
        return torch.zeros(obs.shape[:2], dtype=torch.bool)


def test_mixture_gives_each_robot_one_rule_for_the_whole_episode():
    from baselines import Mixture

    obs = hand_obs(ALL_STATES, B=500)
    codes = torch.tensor(ALL_STATES).expand(500, -1)
    can = (codes == LOST) | (codes == PL)  # the robots individual switching switches
    cfg = make_config("meanfield", N=len(ALL_STATES))
    policy = ready(Mixture(IndividualSwitching(), _Never(), 0.5), cfg, B=500, seed=3)
    first = policy.act(obs)
    assert not first[~can].any()
    share = first[can].float().mean().item()
    # 10,000 independent robots at 0.5: sd 0.005, so 0.02 is four of them
    assert abs(share - 0.5) < 0.02
    for _ in range(3):  # the same robots every step
        assert torch.equal(policy.act(obs), first)
    with pytest.raises(ValueError, match=r"obs is for \(2, 40\).*reset was for \(500, 40\)"):
        policy.act(obs[:2])
    policy.reset(cfg, 500, torch.Generator().manual_seed(4))
    assert not torch.equal(policy.act(obs), first)  # a reset draws the split again
    assert not ready(Mixture(IndividualSwitching(), _Never(), 0.0), cfg, B=500).act(obs).any()
    everyone = ready(Mixture(IndividualSwitching(), _Never(), 1.0), cfg, B=500).act(obs)
    assert torch.equal(everyone, IndividualSwitching().act(obs))


def test_mixture_of_share_one_is_its_first_rule_on_the_core():
    from baselines import Mixture

    cfg = make_config("meanfield", r_int=1.0, T=200.0)
    alone = evaluate(IndividualSwitching(), cfg, 16, seed=5)
    mixed = evaluate(Mixture(IndividualSwitching(), FeedbackSwitching(1.0, 0.005, 0.015), 1.0),
                     cfg, 16, seed=5)
    assert np.array_equal(alone.steady, mixed.steady)


@pytest.mark.parametrize("share", [-0.1, 1.5, math.nan, math.inf, True, "0.5", None])
def test_mixture_refuses_a_share_outside_0_1(share):
    from baselines import Mixture

    with pytest.raises(ValueError, match=r"share=.* must be a float in \[0, 1\]"):
        Mixture(IndividualSwitching(), _Never(), share)


def test_mixture_refuses_what_is_not_a_rule_and_rules_that_set_the_start():
    from baselines import Mixture

    with pytest.raises(ValueError, match="second=.*must be a baselines.Policy"):
        Mixture(IndividualSwitching(), "feedback", 0.5)
    with pytest.raises(RuntimeError, match="before reset"):
        Mixture(IndividualSwitching(), _Never(), 0.5).act(hand_obs(ALL_STATES))
    mixed = Mixture(IndividualSwitching(), FixedModes(3), 0.5)
    with pytest.raises(ValueError, match="sets the initial PLs"):
        evaluate(mixed, make_config("meanfield", T=10.0), 2)
