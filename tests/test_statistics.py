"""Simulation against the mean-field model, within stated statistical tolerances.

The batched core runs B swarms of the ``meanfield`` preset at once (N=30, r_L=0.04,
tau_p=100 s, dt=0.25 s, Poisson loss and interactions, exponential PL_dagger, basic
collaboration). The steady-state productivity of a swarm is its time average of the
DR_NotLost fraction over the second half of the episode; the test compares the mean over
swarms with the analytic value. Each tolerance is budgeted in a comment as
4 standard errors (std over swarms / sqrt(B), measured) + the discretization bias
(derived in the comment) + any mean-field bias (measured), and must fit in 3 %.
"""

from __future__ import annotations

import math

import pytest
import torch

from sacrifice_env import AgentState, Simulator, make_config
from sacrifice_env import analytic as an

LOST, PL = int(AgentState.DR_Lost), int(AgentState.PL)
R_L, TAU_P = 0.04, 100.0


def steady_productivity(cfg, B, policy, seed=0):
    """Mean over B swarms of the second-half time average of the NL fraction, and its
    standard error (swarms are independent)."""
    sim = Simulator(cfg)
    state = sim.init(B)
    gen = torch.Generator().manual_seed(seed)
    policy_gen = torch.Generator().manual_seed(seed + 1)  # the policy's own randomness
    n = cfg.n_steps
    total = torch.zeros(B, dtype=torch.float64)
    for t in range(n):
        code = sim.agent_state(state)
        sim.step(state, policy(code, policy_gen), gen)
        if t >= n // 2:
            total += (sim.agent_state(state) == AgentState.DR_NotLost).to(torch.float64).mean(1)
    per_swarm = total / (n - n // 2)
    return per_swarm.mean().item(), per_swarm.std().item() / math.sqrt(B)


def keep(code, gen):
    return torch.zeros_like(code, dtype=torch.bool)


def collaborative(r_ms, dt):
    """A lost DR or a PL switches at rate r_ms (probability 1 - exp(-r_ms dt) per step)."""
    p = -math.expm1(-r_ms * dt)

    def act(code, gen):
        return ((code == LOST) | (code == PL)) & (torch.rand(code.shape, generator=gen) < p)

    return act


def relaxation_time(N, r_int, r_ms):
    return 1.0 / -max(an.collaborative_eigenvalues(N, R_L, r_int, TAU_P, r_ms).real)


# --- fixed modes, eq. 2 -----------------------------------------------------------------------
def fixed_in_steps(N, n_pl, r_int, dt):
    """Eq. 2's chain in steps of dt: a DR is lost with p = 1 - exp(-r_L dt), then (same step)
    meets one of the PLs with q = 1 - exp(-k n_pl dt), the Poisson thinning of the events."""
    p = -math.expm1(-R_L * dt)
    q = -math.expm1(-float(an.pair_rate(N, r_int)) * n_pl * dt)
    return (N - n_pl) / N * q / (q + p * (1 - q))


# With PLs that never switch, the DRs are two-state chains (lost at r_L, corrected at
# k N_PL), so eq. 2 is exact in continuous time: no mean-field bias. In steps of dt the
# stationary NL probability is q / (q + p (1 - q)) (fixed_in_steps) instead of
# k N_PL / (k N_PL + r_L): a +0.5 % discretization bias at all three points (about
# r_L dt / 2). Measured SE (B=400, T=1000 s, the second half ~10-60 relaxation times
# 1/(r_L + k N_PL)): 0.5 %, 0.19 %, 0.08 % of the value; 4 SE + bias = 2.5 %, 1.3 %, 0.8 %
# < 3 %. The step-exact value is also checked, to 4 SE, which resolves errors of ~1 %.
@pytest.mark.slow
@pytest.mark.parametrize("r_int, n_pl", [(1.0, 5), (3.0, 8), (10.0, 6)])
def test_fixed_modes_match_eq2(r_int, n_pl):
    cfg = make_config("meanfield", r_int=r_int, initial_pl=n_pl, T=1000.0)
    theory = an.fixed_mode_productivity(cfg.N, n_pl, R_L, r_int)
    assert cfg.T / 2 > 10 / -an.fixed_mode_eigenvalue(cfg.N, n_pl, R_L, r_int)  # burn-in
    sim, se = steady_productivity(cfg, B=400, policy=keep)
    assert se < 0.006 * theory  # the budget above holds
    assert sim == pytest.approx(theory, rel=0.03), (sim, se, theory)
    assert abs(sim - fixed_in_steps(cfg.N, n_pl, r_int, cfg.dt)) < 4 * se


# Individual switching against eq. 6 is tested through the baseline itself, in
# tests/test_baselines.py.


# --- collaborative switching, eq. 7 -------------------------------------------------------------
# Eq. 8 is mean-field: its correction term k n_PL n_Lost replaces E[n_PL n_Lost] by
# E[n_PL] E[n_Lost]. In a swarm of 30 the two counts are anti-correlated (more PLs, fewer
# lost), so corrections are rarer than eq. 8 says and the simulation falls below eq. 7 where
# corrections carry the swarm: measured at N=30, -4.3 % at (r_int=10, r_ms=0.03), -2.7 % at
# (1, 0.01), -2 % at (1, 0.1). That gap is a finite-N effect, not a bug: at (r_int=10, r_ms=0.03)
# with r_int scaled to keep k (N - 1) fixed, it is -4.3 % at N=30, -1.2 % at N=120 and -0.7 %
# at N=240 (about 1/N; the last test below checks N=240). At N=30 the test takes points where
# switching, not correction, dominates the flows and the measured mean-field bias is small:
# (r_int=0.3, r_ms=0.1): -0.1 % to -1.1 %, (1.0, 0.3): -0.1 % to -0.65 % (four runs, seeds
# 0-2 and one more; both include the discretization bias, about -0.5 % as for eq. 6). Measured
# SE (B=400, T=1500 s): 0.42-0.45 %, so 4 SE + the mean bias (-0.6 %) = 2.4 % < 3 %. Eq. 7 is 13 % and 5 % below eq. 6 there, and far from the fixed
# optimum, so the test tells the strategies apart.
@pytest.mark.slow
@pytest.mark.parametrize("r_int, r_ms", [(0.3, 0.1), (1.0, 0.3)])
def test_collaborative_switching_matches_eq7(r_int, r_ms):
    cfg = make_config("meanfield", r_int=r_int, T=1500.0)
    theory = an.collaborative_productivity(cfg.N, R_L, r_int, TAU_P, r_ms)
    assert cfg.T / 2 > 5 * relaxation_time(cfg.N, r_int, r_ms)
    sim, se = steady_productivity(cfg, B=400, policy=collaborative(r_ms, cfg.dt))
    assert se < 0.006 * theory
    assert sim == pytest.approx(theory, rel=0.03), (sim, se, theory)


# Where corrections dominate, a larger swarm approaches eq. 7 (see above): N=240 with
# r_int = 10 (N - 1) / 29, the pair rate times N - 1 of N=30 at r_int=10. Measured over four
# runs: -0.7 % to +0.1 % (mean-field + discretization bias), SE 0.33-0.37 % (B=50), so
# 4 SE + bias = 2.2 % < 3 %. At N=30 the same point misses by 4.3 %.
@pytest.mark.slow
def test_collaborative_switching_approaches_eq7_in_a_large_swarm():
    N, r_ms = 240, 0.03
    r_int = 10.0 * (N - 1) / 29
    cfg = make_config("meanfield", N=N, r_int=r_int, T=1500.0)
    theory = an.collaborative_productivity(N, R_L, r_int, TAU_P, r_ms)
    assert cfg.T / 2 > 5 * relaxation_time(N, r_int, r_ms)
    sim, se = steady_productivity(cfg, B=50, policy=collaborative(r_ms, cfg.dt))
    assert se < 0.005 * theory
    assert sim == pytest.approx(theory, rel=0.03), (sim, se, theory)


# --- the random parts of one step (fast) ------------------------------------------------------
def test_poisson_loss_probability_per_step():
    cfg = make_config("meanfield", N=50, r_int=0.0, r_L=0.4)
    sim = Simulator(cfg)
    state = sim.init(2000)
    sim.step(state, torch.zeros((2000, 50), dtype=torch.bool), torch.Generator().manual_seed(0))
    lost = (sim.agent_state(state) == LOST).to(torch.float64)
    p = -math.expm1(-cfg.r_L * cfg.dt)
    assert abs(lost.mean().item() - p) < 5 * math.sqrt(p * (1 - p) / lost.numel())


def test_exponential_pl_dagger_length():
    # PL_dagger lasts ceil(X / dt) steps, X ~ Exp(mean tau_p): P(steps > j) = exp(-j dt / tau_p)
    cfg = make_config("meanfield", N=100, tau_p=5.0, dt=0.5)
    sim = Simulator(cfg)
    steps = sim.draw(sim.init(1000), torch.Generator().manual_seed(0)).pd_steps
    steps = steps.to(torch.float64).flatten()
    n = steps.numel()
    assert int(steps.min()) >= 1
    for j in (1, 5, 10, 20):
        p = math.exp(-j * cfg.dt / cfg.tau_p)
        assert abs((steps > j).double().mean().item() - p) < 5 * math.sqrt(p * (1 - p) / n), j
    mean = 1 / -math.expm1(-cfg.dt / cfg.tau_p)  # geometric mean, tau_p / dt + ~1/2
    assert abs(steps.mean().item() - mean) < 5 * steps.std().item() / math.sqrt(n)
