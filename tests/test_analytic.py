"""The mean-field model (paper section 4): eqs. 2, 3, 6, 7 and 8, checked against their
defining properties (optimality, fixed points, limits) rather than against numbers."""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np
import pytest

from sacrifice_env import analytic as an

# (N, r_L, r_int, tau_p): Fig. 4's parameters at several interaction rates, and others
POINTS = [
    (30, 0.04, 1.0, 100.0),
    (30, 0.04, 10.0, 100.0),
    (30, 0.04, 0.1, 100.0),
    (10, 0.2, 0.5, 2.0),
    (5, 1.0, 50.0, 0.5),
    (100, 0.01, 3.0, 20.0),
]


def paper_f_star(N, r_L, r_int):
    """Eq. 3 as printed in the paper."""
    c = r_L * (N - 1) / (2 * r_int)
    return c * (-1 + math.sqrt(1 + 2 * r_int / ((N - 1) * r_L)))


def exact_lost(N, r_L, r_int, tau_p, r_ms, digits=60):
    """n_Lost at the steady state of eq. 8 in 60-digit decimal arithmetic: the positive root
    of k L^2 + b L - r_L N = 0 (derived in test_steady_state_is_a_fixed_point_of_eq8)."""
    with localcontext() as ctx:
        ctx.prec = digits
        N, r_L, r_int, tau_p, r_ms = (Decimal(repr(float(v))) for v in (N, r_L, r_int, tau_p, r_ms))
        k = 2 * r_int / (N * (N - 1))
        b = r_ms + r_L * (2 + r_ms * tau_p)
        return float((-b + (b * b + 4 * k * r_L * N).sqrt()) / (2 * k))


# --- eqs. 2 and 3: fixed modes ----------------------------------------------------------------
@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS)
def test_optimal_fraction_maximizes_fixed_mode_productivity(N, r_L, r_int, tau_p):
    f = np.linspace(0, 1, 400_001)[1:-1]
    grid = an.fixed_mode_productivity(N, f * N, r_L, r_int)
    f_star = an.optimal_pl_fraction(N, r_L, r_int)
    best = an.fixed_mode_productivity(N, f_star * N, r_L, r_int)
    assert 0 < f_star < 1
    assert best >= grid.max() - 1e-12
    assert abs(f_star - f[np.argmax(grid)]) < 1e-3  # the grid's maximum is next to it


@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS)
def test_optimal_fraction_is_the_papers_eq3(N, r_L, r_int, tau_p):
    # the paper's form is well-conditioned here: 2 r_int / ((N-1) r_L) is not small
    assert an.optimal_pl_fraction(N, r_L, r_int) == pytest.approx(paper_f_star(N, r_L, r_int),
                                                                  rel=1e-12)


def test_optimal_fraction_keeps_precision_where_the_papers_form_cancels():
    # x = 2 r_int / ((N-1) r_L) -> 0: f* -> 1/2 - x/8 + ...; the paper's form cancels
    N, r_L = 30, 1.0
    for r_int in (1e-9, 1e-12, 1e-15):
        x = 2 * r_int / ((N - 1) * r_L)
        series = 0.5 - x / 8 + x * x / 16
        assert an.optimal_pl_fraction(N, r_L, r_int) == pytest.approx(series, rel=1e-14)
    assert abs(paper_f_star(N, r_L, 1e-15) - 0.5) > 1e-3  # what the paper's form gives


@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS)
def test_best_integer_n_pl_is_the_best_of_all_integers(N, r_L, r_int, tau_p):
    n = np.arange(1, N)
    values = an.fixed_mode_productivity(N, n, r_L, r_int)
    best = an.optimal_fixed_n_pl(N, r_L, r_int)
    assert an.fixed_mode_productivity(N, best, r_L, r_int) == values.max()


def test_fixed_mode_productivity_is_zero_without_pl_or_without_dr():
    assert an.fixed_mode_productivity(30, 0, 0.04, 1.0) == 0.0
    assert an.fixed_mode_productivity(30, 30, 0.04, 1.0) == 0.0
    assert an.fixed_mode_productivity(30, 5, 0.04, 0.0) == 0.0


def test_fixed_mode_productivity_is_the_steady_state_of_eq1():
    # eq. 1 is eq. 8 with r_ms = 0; its steady state from any start is eq. 2
    N, n_pl, r_L, r_int = 30, 7, 0.04, 2.0
    n = an.collaborative_transient(N, r_L, r_int, 100.0, 0.0, [N - n_pl, 0, 0, n_pl], [0, 2000])
    assert n[-1, 0] / N == pytest.approx(an.fixed_mode_productivity(N, n_pl, r_L, r_int), rel=1e-6)


# --- eq. 6: individual switching -----------------------------------------------------------
def test_individual_switching_is_the_steady_state_of_eq4():
    r_L, tau_p, N = 0.04, 100.0, 30
    n = an.individual_transient(r_L, tau_p, [N, 0, 0, 0], [0, 2000])
    assert n[-1, 0] / N == pytest.approx(an.individual_switching_productivity(r_L, tau_p), rel=1e-6)
    assert an.individual_switching_productivity(r_L, tau_p) == pytest.approx(
        (1 / tau_p) / (1 / tau_p + r_L), rel=1e-15
    )


# --- eqs. 7 and 8: collaborative switching --------------------------------------------------
R_MS = [1e-4, 1e-2, 0.1, 1.0, 30.0]


@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS)
@pytest.mark.parametrize("r_ms", R_MS)
def test_steady_state_is_a_fixed_point_of_eq8(N, r_L, r_int, tau_p, r_ms):
    occ = an.collaborative_steady_state(N, r_L, r_int, tau_p, r_ms)
    n = occ.as_array()
    assert n.sum() == pytest.approx(N, rel=1e-12)
    assert (n >= 0).all()
    assert occ.PL == pytest.approx(occ.DR_Lost, rel=1e-12)  # n_PL = n_Lost
    rhs = an.collaborative_rhs(0.0, n, N, r_L, r_int, tau_p, r_ms)
    # each flow is at most N times the fastest rate: zero up to rounding of those flows
    scale = N * max(r_L, r_ms, 1 / tau_p, float(an.pair_rate(N, r_int)) * N)
    assert np.abs(rhs).max() <= 1e-12 * scale
    # eq. 7: <Pi>/N = 1 - (2 + r_ms / r_p) n_PL / N
    prod = an.collaborative_productivity(N, r_L, r_int, tau_p, r_ms)
    assert prod == pytest.approx(1 - (2 + r_ms * tau_p) * occ.PL / N, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS)
def test_collaborative_limits(N, r_L, r_int, tau_p):
    fixed_best = an.fixed_mode_productivity(N, an.optimal_pl_fraction(N, r_L, r_int) * N,
                                            r_L, r_int)
    individual = an.individual_switching_productivity(r_L, tau_p)
    # r_ms -> 0: the optimal continuous fixed configuration
    assert an.collaborative_productivity(N, r_L, r_int, tau_p, 0.0) == pytest.approx(
        fixed_best, rel=1e-12)
    assert an.collaborative_productivity(N, r_L, r_int, tau_p, 1e-12) == pytest.approx(
        fixed_best, rel=1e-8)
    # r_ms -> inf: individual switching
    assert an.collaborative_productivity(N, r_L, r_int, tau_p, 1e12) == pytest.approx(
        individual, rel=1e-8)
    assert an.collaborative_productivity(N, r_L, r_int, tau_p, np.inf) == pytest.approx(
        individual, rel=1e-12)


R_MS_EXTREME = [0.0, 1e-12, 1e-9, 1e-6, 1e-3, 1.0, 1e3, 1e6, 1e9, 1e12, 1e200, np.inf]
R_INT_RANGE = [1e-3, 1e-2, 1e-1, 1.0, 10.0, 1e2, 1e3, 1e4]


def test_steady_state_is_finite_and_ordered_over_extreme_rates():
    r_ms = np.array(R_MS_EXTREME)[None, :]
    r_int = np.array(R_INT_RANGE)[:, None]
    N, r_L, tau_p = 30, 0.04, 100.0
    with np.errstate(all="raise"):
        prod = an.collaborative_productivity(N, r_L, r_int, tau_p, r_ms)
        occ = an.collaborative_steady_state(N, r_L, r_int, tau_p, r_ms).as_array()
    assert prod.shape == (len(R_INT_RANGE), len(R_MS_EXTREME))
    assert np.isfinite(prod).all() and (prod >= 0).all() and (prod <= 1).all()
    assert np.isfinite(occ).all() and (occ >= 0).all()
    assert np.allclose(occ.sum(axis=-1), N, rtol=1e-12)
    # more interactions never hurt: productivity non-decreasing in r_int at every r_ms
    assert (np.diff(prod, axis=0) >= -1e-15).all()
    # faster switching leaves fewer robots lost
    lost = occ[..., 1]
    assert (np.diff(lost, axis=1) <= 1e-15 * N).all()
    # and the two ends are the fixed optimum and individual switching at every r_int
    assert prod[:, -1] == pytest.approx(an.individual_switching_productivity(r_L, tau_p), rel=1e-12)
    fixed = an.fixed_mode_productivity(N, an.optimal_pl_fraction(N, r_L, r_int[:, 0]) * N,
                                       r_L, r_int[:, 0])
    assert prod[:, 0] == pytest.approx(fixed, rel=1e-9)


def test_steady_state_is_finite_up_to_the_largest_float():
    r_ms = np.array([1e300, 1e306, 1e307, np.finfo(float).max])
    prod = an.collaborative_productivity(30, 0.04, 1.0, 100.0, r_ms)
    assert np.isfinite(prod).all()


@pytest.mark.parametrize(
    "r_ms, r_int, naive_error",
    [
        (1e6, 1.0, 0.1),  # r_ms -> inf: b huge, -b + sqrt(b^2 + ...) cancels
        (1e9, 10.0, 0.5),
        (1e12, 1.0, 0.5),  # the naive root is 0 or garbage
        (1.0, 1e-12, 0.1),  # r_int -> 0: k tiny, the same cancellation
        (1e-3, 1e-12, 1e-5),
        (0.01, 1.0, 0.0),  # well-conditioned: both agree
        (0.1, 1e4, 0.0),
    ],
)
def test_stable_root_matches_high_precision_where_the_naive_root_fails(r_ms, r_int, naive_error):
    N, r_L, tau_p = 30, 0.04, 100.0
    exact = exact_lost(N, r_L, r_int, tau_p, r_ms)
    ours = an.collaborative_steady_state(N, r_L, r_int, tau_p, r_ms).DR_Lost
    assert ours == pytest.approx(exact, rel=1e-14)
    # the textbook root in float64, for contrast: it loses (at least) this relative accuracy
    k = 2 * r_int / (N * (N - 1))
    b = r_ms + r_L * (2 + r_ms * tau_p)
    naive = (-b + math.sqrt(b * b + 4 * k * r_L * N)) / (2 * k)
    if naive_error:
        assert abs(naive - exact) / exact > naive_error
    else:
        assert naive == pytest.approx(exact, rel=1e-13)


# --- the analytic optimum -------------------------------------------------------------------
@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS)
def test_analytic_optimum_is_the_best_of_a_dense_search(N, r_L, r_int, tau_p):
    opt = an.analytic_optimum(N, r_L, r_int, tau_p)
    integers = an.fixed_mode_productivity(N, np.arange(1, N), r_L, r_int)
    continuous = an.fixed_mode_productivity(N, np.linspace(0, N, 200_001)[1:-1], r_L, r_int)
    r_ms = np.concatenate([[0.0], np.logspace(-10, 10, 4001), [np.inf]])
    collab = an.collaborative_productivity(N, r_L, r_int, tau_p, r_ms)
    individual = an.individual_switching_productivity(r_L, tau_p)
    searched = max(integers.max(), continuous.max(), collab.max(), individual)
    assert opt.productivity >= searched - 1e-12
    assert opt.productivity <= searched + 1e-6  # a search this fine comes that close
    # each family's best is at least what the search found in it
    assert opt.by_strategy["fixed_integer"] == pytest.approx(integers.max(), rel=1e-15)
    assert opt.by_strategy["fixed"] >= continuous.max() - 1e-12
    assert opt.by_strategy["collaborative"] >= collab.max() - 1e-9
    assert opt.by_strategy["individual"] == pytest.approx(individual, rel=1e-15)
    # the strategy named attains it, with the parameter reported
    # (ties within 1e-12 go to the first family listed, so compare to that precision)
    assert opt.by_strategy[str(opt.strategy)] == pytest.approx(opt.productivity, rel=1e-12)
    if opt.strategy in ("fixed", "fixed_integer"):
        value = an.fixed_mode_productivity(N, opt.parameter, r_L, r_int)
    elif opt.strategy == "collaborative":
        value = an.collaborative_productivity(N, r_L, r_int, tau_p, opt.parameter)
    else:
        value = individual
    assert value == pytest.approx(opt.productivity, rel=1e-12)


def test_analytic_optimum_strategy_depends_on_interaction_rate():
    # few interactions: a PL rarely meets anyone, so switching alone is best; many: fixed PLs
    low = an.analytic_optimum(30, 0.04, 0.01, 100.0)
    high = an.analytic_optimum(30, 0.04, 10.0, 100.0)
    assert low.strategy == "individual"
    assert high.strategy == "fixed"


# --- transients and stability ---------------------------------------------------------------
@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS[:4])
@pytest.mark.parametrize("r_ms", [0.01, 0.3, 5.0])
def test_transient_converges_to_the_steady_state(N, r_L, r_int, tau_p, r_ms):
    slowest = -max(np.real(an.collaborative_eigenvalues(N, r_L, r_int, tau_p, r_ms)))
    t = np.linspace(0, 40 / slowest, 50)
    for n0 in ([N, 0, 0, 0], [0, N / 2, 0, N / 2], [N / 4] * 4):
        n = an.collaborative_transient(N, r_L, r_int, tau_p, r_ms, n0, t)
        assert n.shape == (50, 4)
        assert np.allclose(n.sum(axis=1), N, rtol=1e-6)  # the ODE conserves N
        steady = an.collaborative_steady_state(N, r_L, r_int, tau_p, r_ms).as_array()
        assert n[-1] == pytest.approx(steady, rel=1e-5, abs=1e-6 * N)


@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS)
@pytest.mark.parametrize("r_ms", [1e-4, 0.01, 0.3, 5.0, 1e3])
def test_steady_state_is_stable(N, r_L, r_int, tau_p, r_ms):
    eig = an.collaborative_eigenvalues(N, r_L, r_int, tau_p, r_ms)
    assert eig.shape == (3,)
    assert (np.real(eig) < 0).all()


@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS[:3])
@pytest.mark.parametrize("r_ms", [0.01, 1.0])
def test_jacobian_matches_finite_differences_of_eq8(N, r_L, r_int, tau_p, r_ms):
    occ = an.collaborative_steady_state(N, r_L, r_int, tau_p, r_ms).as_array()

    def reduced(x):  # (L, D, P) -> (dL, dD, dP) with NL = N - L - D - P
        n = np.concatenate([[N - x.sum()], x])
        return an.collaborative_rhs(0.0, n, N, r_L, r_int, tau_p, r_ms)[1:]

    x0, h = occ[1:], 1e-6 * N
    numeric = np.column_stack([(reduced(x0 + h * e) - reduced(x0 - h * e)) / (2 * h)
                               for e in np.eye(3)])
    analytic = an.collaborative_jacobian(N, r_L, r_int, tau_p, r_ms)
    assert analytic == pytest.approx(numeric, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("N, r_L, r_int, tau_p", POINTS)
def test_fixed_mode_eigenvalue_is_negative_and_sets_the_relaxation(N, r_L, r_int, tau_p):
    n_pl = max(1, N // 4)
    lam = an.fixed_mode_eigenvalue(N, n_pl, r_L, r_int)
    assert lam < 0
    # eq. 1 relaxes as exp(lam t): after one time constant the gap is down by e
    steady = an.fixed_mode_productivity(N, n_pl, r_L, r_int) * N
    n = an.collaborative_transient(N, r_L, r_int, tau_p, 0.0, [N - n_pl, 0, 0, n_pl],
                                   [0.0, -1 / lam])
    assert (n[1, 0] - steady) / (n[0, 0] - steady) == pytest.approx(math.exp(-1), rel=1e-5)


# --- vectorization ---------------------------------------------------------------------------
def test_functions_broadcast_like_numpy():
    N = np.array([10, 30])[:, None, None]  # (2, 1, 1)
    r_int = np.array([0.5, 1.0, 10.0])[None, :, None]  # (1, 3, 1)
    r_ms = np.array([0.0, 0.01, 1.0, np.inf])  # (4,)
    r_L, tau_p = 0.04, 100.0
    shape = (2, 3, 4)
    prod = an.collaborative_productivity(N, r_L, r_int, tau_p, r_ms)
    assert prod.shape == shape
    occ = an.collaborative_steady_state(N, r_L, r_int, tau_p, r_ms)
    assert occ.as_array().shape == shape + (4,)
    for idx in np.ndindex(shape):
        i, j, m = idx
        one = an.collaborative_productivity(int(N[i, 0, 0]), r_L, float(r_int[0, j, 0]), tau_p,
                                            float(r_ms[m]))
        assert np.ndim(one) == 0 and prod[idx] == one
    n_pl = np.array([1.0, 2.5, 5.0, 9.0])
    assert an.fixed_mode_productivity(N, n_pl, r_L, r_int).shape == shape
    assert an.optimal_pl_fraction(N, r_L, r_int).shape == (2, 3, 1)
    assert an.optimal_fixed_n_pl(N, r_L, r_int).shape == (2, 3, 1)
    assert an.individual_switching_productivity(np.array([0.01, 0.04]), tau_p).shape == (2,)
    assert an.adaptive_productivity(N, r_L, r_int, tau_p, np.array([0.1, 1.0])[None, None, :]
                                    ).shape == (2, 3, 2)
    assert an.fixed_mode_eigenvalue(N, n_pl, r_L, r_int).shape == shape
    opt = an.analytic_optimum(N, r_L, r_int, tau_p)
    assert opt.productivity.shape == (2, 3, 1) and opt.strategy.shape == (2, 3, 1)
    assert opt.productivity[1, 1, 0] == an.analytic_optimum(30, r_L, 1.0, tau_p).productivity
    # scalars in, scalars out
    assert np.ndim(an.collaborative_productivity(30, r_L, 1.0, tau_p, 0.1)) == 0
    assert np.ndim(an.analytic_optimum(30, r_L, 1.0, tau_p).productivity) == 0


def test_adaptive_switching_is_collaborative_at_alpha_over_r_int():
    alpha, r_int = 0.01, np.array([0.5, 2.0, 8.0])
    assert an.adaptive_productivity(30, 0.04, r_int, 100.0, alpha) == pytest.approx(
        an.collaborative_productivity(30, 0.04, r_int, 100.0, alpha / r_int), rel=1e-15)


def test_eigenvalues_broadcast():
    eig = an.collaborative_eigenvalues(30, 0.04, np.array([1.0, 10.0]), 100.0, 0.1)
    assert eig.shape == (2, 3)
