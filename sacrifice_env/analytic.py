"""The mean-field model of paper section 4, vectorized over numpy arrays.

Notation as in the paper: ``N`` robots, loss rate ``r_L``, swarm-wide interaction rate
``r_int`` (so a given pair meets at rate ``k = 2 r_int / (N (N - 1))``), re-localization
penalty ``tau_p`` (``r_p = 1 / tau_p``), mode-switching rate ``r_ms``. Every function
broadcasts its arguments like numpy and returns floats or arrays.

Steady state of collaborative mode-switching, eq. (8). With L lost DRs, D in PL_dagger,
P PLs and NL = N - L - D - P not-lost DRs, setting the derivatives to zero gives
D = r_ms L / r_p, P = L, and ``k L^2 + b L - r_L N = 0`` with
``b = r_ms + r_L (2 + r_ms / r_p)``. Its positive root is computed as
``L = 2 r_L N / (b + sqrt(b^2 + 4 k r_L N))``, which keeps full precision when ``b`` is
large (r_ms -> inf) and when ``k`` is small (r_int -> 0), where the textbook form
``(-b + sqrt(...)) / 2k`` cancels catastrophically.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

ArrayLike = float | np.ndarray


def pair_rate(N: ArrayLike, r_int: ArrayLike) -> np.ndarray:
    """k = 2 r_int / (N (N - 1)): the rate at which one given pair of robots meets."""
    N = np.asarray(N, dtype=float)
    return 2.0 * np.asarray(r_int, dtype=float) / (N * (N - 1.0))


def fixed_mode_productivity(N: ArrayLike, n_pl: ArrayLike, r_L: ArrayLike, r_int: ArrayLike):
    """Eq. (2): steady-state <Pi>/N with ``n_pl`` PLs that never switch (basic collaboration).

    ``n_pl`` may be fractional (the continuous relaxation). Zero with no PL or all PLs."""
    N, n_pl, r_L, r_int = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (N, n_pl, r_L, r_int)))
    f = n_pl / N
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (1.0 - f) / (1.0 + r_L * (N - 1.0) / (2.0 * r_int) / f)
    out = np.where((f <= 0.0) | (f >= 1.0) | (r_int <= 0.0), 0.0, out)
    return out[()] if out.ndim == 0 else out


def optimal_pl_fraction(N: ArrayLike, r_L: ArrayLike, r_int: ArrayLike):
    """Eq. (3): the fraction N_PL/N maximizing eq. (2), as a continuous number.

    Written as 1 / (1 + sqrt(1 + x)) with x = 2 r_int / ((N - 1) r_L), which equals the
    paper's (-1 + sqrt(1 + x)) / x without its cancellation at small x."""
    N, r_L, r_int = (np.asarray(v, dtype=float) for v in (N, r_L, r_int))
    x = 2.0 * r_int / ((N - 1.0) * r_L)
    out = 1.0 / (1.0 + np.sqrt(1.0 + x))
    return out[()] if np.ndim(out) == 0 else out


def optimal_fixed_n_pl(N: ArrayLike, r_L: ArrayLike, r_int: ArrayLike):
    """The best integer N_PL for eq. (2): floor or ceil of N f*, whichever is better."""
    N, r_L, r_int = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (N, r_L, r_int)))
    star = optimal_pl_fraction(N, r_L, r_int) * N
    lo = np.clip(np.floor(star), 1.0, N - 1.0)
    hi = np.clip(np.ceil(star), 1.0, N - 1.0)
    better_hi = fixed_mode_productivity(N, hi, r_L, r_int) > fixed_mode_productivity(N, lo, r_L, r_int)
    out = np.where(better_hi, hi, lo).astype(int)
    return out[()] if out.ndim == 0 else out


def individual_switching_productivity(r_L: ArrayLike, tau_p: ArrayLike,
                                      decision_every: ArrayLike = 0.0):
    """Eq. (6): r_p / (r_p + r_L), switching on getting lost, no collaboration.

    ``decision_every`` (seconds, beyond the paper): a robot that may switch only on a grid
    of decisions that far apart, as a learned policy trained with an action repeat does.
    Loss and the end of PL_dagger fall at a uniformly distributed phase of the grid, so
    the robot waits half an interval on average, lost, and half an interval as a PL: a
    cycle of 1/r_L + tau_p + decision_every, of which 1/r_L is work (renewal-reward, no
    corrections, so the limit r_int -> 0). 0 gives eq. (6)."""
    r_L, tau_p, every = (np.asarray(v, dtype=float) for v in (r_L, tau_p, decision_every))
    if np.any(every < 0) or not np.all(np.isfinite(every)):
        raise ValueError(f"decision_every={decision_every!r} out of range: must be >= 0 seconds")
    out = 1.0 / (1.0 + r_L * (tau_p + every))
    return out[()] if np.ndim(out) == 0 else out


@dataclass(frozen=True)
class Occupancy:
    """Mean numbers of robots in each state (arrays broadcast from the arguments)."""

    DR_NotLost: np.ndarray
    DR_Lost: np.ndarray
    PL_dagger: np.ndarray
    PL: np.ndarray

    def as_array(self) -> np.ndarray:
        """Stacked on a last axis of length 4, in AgentState order."""
        return np.stack([self.DR_NotLost, self.DR_Lost, self.PL_dagger, self.PL], axis=-1)


def collaborative_steady_state(N, r_L, r_int, tau_p, r_ms) -> Occupancy:
    """The steady state of eq. (8): mean occupancies for mode-switching rate ``r_ms``."""
    N, r_L, r_int, tau_p, r_ms = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (N, r_L, r_int, tau_p, r_ms))
    )
    k = pair_rate(N, r_int)
    with np.errstate(over="ignore", invalid="ignore"):
        ratio = r_ms * tau_p  # r_ms / r_p
        b = r_ms + r_L * (2.0 + ratio)
        lost = 2.0 * r_L * N / (b + np.hypot(b, 2.0 * np.sqrt(k * r_L * N)))
        # r_ms so large that r_ms * tau_p overflows behaves as r_ms = inf (individual
        # switching): nobody stays lost, and PL_dagger holds the eq. (6) share
        huge = ~np.isfinite(b)
        lost = np.where(huge, 0.0, lost)
        dagger = np.where(huge, N * r_L * tau_p / (1.0 + r_L * tau_p), ratio * lost)
    pl = lost
    not_lost = N - lost - dagger - pl
    return Occupancy(*(a[()] if a.ndim == 0 else a for a in (not_lost, lost, dagger, pl)))


def collaborative_productivity(N, r_L, r_int, tau_p, r_ms):
    """Eq. (7): <Pi>/N = 1 - (2 + r_ms / r_p) <n_PL> / N at the steady state of eq. (8)."""
    occ = collaborative_steady_state(N, r_L, r_int, tau_p, r_ms)
    return occ.DR_NotLost / np.asarray(N, dtype=float)


def adaptive_productivity(N, r_L, r_int, tau_p, alpha):
    """Adaptive mode-switching, r_ms = alpha / r_int, through eq. (7)."""
    r_int = np.asarray(r_int, dtype=float)
    return collaborative_productivity(N, r_L, r_int, tau_p, np.asarray(alpha, dtype=float) / r_int)


# --- the analytic optimum ------------------------------------------------------------------
STRATEGIES = ("fixed", "fixed_integer", "individual", "collaborative")


@dataclass(frozen=True)
class Optimum:
    """Best steady-state productivity over the strategy families, per parameter point.

    ``strategy`` names the family that attains it (one of :data:`STRATEGIES`; ties go to the
    first in that order), ``parameter`` is its N_PL (fixed families) or r_ms
    (collaborative; NaN for individual). ``by_strategy`` holds every family's best."""

    productivity: np.ndarray
    strategy: np.ndarray
    parameter: np.ndarray
    by_strategy: dict[str, np.ndarray]
    best_r_ms: np.ndarray


def _best_collaborative(N: float, r_L: float, r_int: float, tau_p: float) -> tuple[float, float]:
    """Best eq. (7) over r_ms in [0, inf]: the two ends and a bounded search in log r_ms."""
    def neg(log_r):
        return -float(collaborative_productivity(N, r_L, r_int, tau_p, np.exp(log_r)))

    scale = np.log(max(r_L, 1.0 / tau_p, pair_rate(N, r_int)))
    res = minimize_scalar(neg, bounds=(scale - 30.0, scale + 30.0), method="bounded",
                          options={"xatol": 1e-10})
    candidates = [
        (float(collaborative_productivity(N, r_L, r_int, tau_p, 0.0)), 0.0),
        (-res.fun, float(np.exp(res.x))),
        (float(collaborative_productivity(N, r_L, r_int, tau_p, np.inf)), np.inf),
    ]
    return max(candidates, key=lambda c: c[0])


def analytic_optimum(N, r_L, r_int, tau_p) -> Optimum:
    """The best productivity any strategy family reaches at (N, r_L, r_int, tau_p).

    Families: fixed modes at the continuous optimum of eq. (3) and at the best integer
    N_PL; individual switching, eq. (6); collaborative switching, eq. (7), over every
    constant r_ms (r_ms -> 0 recovers the continuous fixed optimum, r_ms -> inf individual
    switching)."""
    N, r_L, r_int, tau_p = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (N, r_L, r_int, tau_p))
    )
    f_star = optimal_pl_fraction(N, r_L, r_int)
    n_int = optimal_fixed_n_pl(N, r_L, r_int)
    collab = np.vectorize(_best_collaborative, otypes=[float, float])(N, r_L, r_int, tau_p)
    by = {
        "fixed": np.asarray(fixed_mode_productivity(N, f_star * N, r_L, r_int)),
        "fixed_integer": np.asarray(fixed_mode_productivity(N, n_int, r_L, r_int)),
        "individual": np.asarray(individual_switching_productivity(r_L, tau_p)) * np.ones_like(N),
        "collaborative": np.asarray(collab[0]),
    }
    params = {
        "fixed": f_star * N,
        "fixed_integer": np.asarray(n_int, dtype=float),
        "individual": np.full_like(N, np.nan),
        "collaborative": np.asarray(collab[1]),
    }
    table = np.stack([by[s] for s in STRATEGIES], axis=-1)
    # a relative tolerance so that a family equal to another up to rounding loses the tie
    best = table.max(axis=-1, keepdims=True)
    winner = np.argmax(table >= best * (1.0 - 1e-12), axis=-1)
    strategy = np.asarray(STRATEGIES)[winner]
    parameter = np.take_along_axis(np.stack([params[s] for s in STRATEGIES], axis=-1),
                                   winner[..., None], axis=-1)[..., 0]
    def squeeze(a):
        return a[()] if isinstance(a, np.ndarray) and a.ndim == 0 else a

    return Optimum(
        productivity=squeeze(best[..., 0]),
        strategy=squeeze(strategy),
        parameter=squeeze(parameter),
        by_strategy={k: squeeze(v) for k, v in by.items()},
        best_r_ms=squeeze(np.asarray(collab[1])),
    )


def fix_success_probability(fix_noise: ArrayLike, gamma_thresh: ArrayLike) -> np.ndarray:
    """The chance q that a noisy fix leaves a robot not lost: its residual |Z| fix_noise dp0
    (``SwarmConfig.fix_noise``) is at most the threshold error -log(1 - gamma_thresh) dp0,
    so q = erf(-log(1 - gamma_thresh) / (fix_noise sqrt 2)); 1 for perfect fixes.

    Under memoryless loss and basic collaboration (the ``meanfield`` preset) a fix that
    fails leaves the robot lost and one that succeeds makes it as good as a perfect one, so
    every closed form here holds with the correction rate k replaced by q k: pass q r_int
    for r_int (but the adaptive rule's r_ms = alpha / r_int keeps the true r_int, which is
    what its robots observe). Under smart collaboration or the other loss models a fix's
    residual also shortens the next time to getting lost, and no closed form applies."""
    fix_noise, gamma_thresh = np.broadcast_arrays(np.asarray(fix_noise, dtype=float),
                                                  np.asarray(gamma_thresh, dtype=float))
    with np.errstate(divide="ignore"):
        x = -np.log1p(-gamma_thresh) / (fix_noise * np.sqrt(2.0))
    out = np.where(fix_noise > 0, special.erf(x), 1.0)
    return out[()] if out.ndim == 0 else out


def piecewise_optimum(N: float, r_L: float, tau_p: float, pieces) -> float:
    """The reference of changing interaction regimes (``r_int_schedule``): the analytic
    optimum of each regime, weighted by its duration. ``pieces`` are (r_int, seconds)
    pairs, as :meth:`SwarmConfig.r_int_pieces` gives them. It takes every regime to be in
    its own steady state from its first second, which no strategy can be (the switching
    dynamics relax over about tau_p after each change), so it bounds what any strategy
    reaches without being reachable itself."""
    rates, seconds = (np.asarray(v, dtype=float) for v in zip(*pieces))
    if rates.size == 0 or not np.all(seconds > 0):
        raise ValueError(f"pieces={pieces!r}: must be (r_int, seconds) pairs with seconds > 0")
    best = analytic_optimum(N, r_L, rates, tau_p).productivity
    return float(np.sum(np.asarray(best) * seconds) / np.sum(seconds))


def piecewise_fixed_n_pl(N: int, r_L: float, pieces) -> int:
    """The fixed N_PL (1 .. N - 1) of the best duration-weighted eq. (2) over ``pieces``
    ((r_int, seconds) pairs): :func:`optimal_fixed_n_pl` for changing regimes. A fixed
    mode relaxes within about 1 / (r_L + k N_PL) of a change, so its transients are
    ignored."""
    n_pl = np.arange(1, int(N))
    score = sum(seconds * fixed_mode_productivity(N, n_pl, r_L, rate) for rate, seconds in pieces)
    return int(n_pl[int(np.argmax(score))])


# --- heterogeneous robots (beyond the paper) ----------------------------------------------
def heterogeneous_fixed_productivity(r_L_each, pl, r_int: float) -> float:
    """Eq. (2) for robots with their own loss rates ``r_L_each`` (N,), the robots where
    ``pl`` (N, bool) is True being PLs that never switch. A DR meets the n_PL PLs at rate
    c = k n_PL (k the pair rate), so, memoryless, it is not lost a fraction
    c / (c + r_L_i) of the time: <Pi>/N = sum over DRs of c / (c + r_L_i), over N. With
    one r_L it is eq. (2)."""
    r_L_each, pl = np.asarray(r_L_each, dtype=float), np.asarray(pl, dtype=bool)
    N = r_L_each.size
    c = float(pair_rate(N, r_int)) * pl.sum()
    if c <= 0.0 or pl.all():
        return 0.0
    dr = r_L_each[~pl]
    return float(np.sum(c / (c + dr)) / N)


def heterogeneous_fixed_optimum(r_L_each, r_int: float) -> tuple[float, tuple[int, ...]]:
    """The best fixed configuration of robots with their own loss rates, and its PLs.

    For a given n_PL, c is the same whatever robots are PLs, and a DR's share c / (c + r_L)
    falls as its r_L rises, so the PLs should be the n_PL robots that get lost fastest
    (exchanging a PL with a DR that gets lost faster never lowers the sum). This tries
    every n_PL from 1 to N - 1 with those robots (ties broken by the lower index) and
    returns the best productivity with its PLs' indices, sorted."""
    r_L_each = np.asarray(r_L_each, dtype=float)
    N = r_L_each.size
    order = np.argsort(-r_L_each, kind="stable")  # fastest to get lost first
    best, best_pl = -1.0, ()
    for n_pl in range(1, N):
        pl = np.zeros(N, dtype=bool)
        pl[order[:n_pl]] = True
        value = heterogeneous_fixed_productivity(r_L_each, pl, r_int)
        if value > best:
            best, best_pl = value, tuple(sorted(int(i) for i in order[:n_pl]))
    return best, best_pl


def heterogeneous_individual_productivity(r_L_each, tau_p_each) -> float:
    """Individual switching of robots with their own r_L and tau_p: each robot alone
    cycles through eq. (6), so <Pi>/N is the mean of r_p,i / (r_p,i + r_L,i)."""
    return float(np.mean(individual_switching_productivity(np.asarray(r_L_each, dtype=float),
                                                           np.asarray(tau_p_each, dtype=float))))


# --- transients and stability --------------------------------------------------------------
def collaborative_rhs(t, n, N, r_L, r_int, tau_p, r_ms):
    """Right-hand side of eq. (8) for n = (NL, L, D, P); r_ms = 0 gives fixed modes, eq. (1)."""
    nl, lost, dagger, pl = n
    k = pair_rate(N, r_int)
    r_p = 1.0 / tau_p
    d_lost = r_L * nl - r_ms * lost - k * pl * lost
    d_dagger = r_ms * lost - r_p * dagger
    d_pl = r_p * dagger - r_ms * pl
    return np.array([-(d_lost + d_dagger + d_pl), d_lost, d_dagger, d_pl])


def individual_rhs(t, n, r_L, tau_p):
    """Individual switching, eq. (4), for n = (NL, L, D, P): lost DRs switch at once."""
    nl, lost, dagger, pl = n
    r_p = 1.0 / tau_p
    return np.array([r_p * dagger - r_L * nl, 0.0, r_L * nl - r_p * dagger, 0.0])


def collaborative_transient(N, r_L, r_int, tau_p, r_ms, n0, t_eval):
    """Mean occupancies over time from ``n0`` = (NL, L, D, P), integrating eq. (8).

    Returns an array of shape (len(t_eval), 4). Uses scipy's LSODA, which switches to a
    stiff method where r_ms or r_int make the system stiff."""
    t_eval = np.asarray(t_eval, dtype=float)
    sol = solve_ivp(collaborative_rhs, (0.0, float(t_eval[-1])), np.asarray(n0, dtype=float),
                    t_eval=t_eval, args=(N, r_L, r_int, tau_p, r_ms), method="LSODA",
                    rtol=1e-8, atol=1e-10)
    if not sol.success:
        raise RuntimeError(f"integration failed: {sol.message}")
    return sol.y.T


def individual_transient(r_L, tau_p, n0, t_eval):
    """Mean occupancies over time from ``n0`` under individual switching, eq. (4)."""
    t_eval = np.asarray(t_eval, dtype=float)
    sol = solve_ivp(individual_rhs, (0.0, float(t_eval[-1])), np.asarray(n0, dtype=float),
                    t_eval=t_eval, args=(r_L, tau_p), method="LSODA", rtol=1e-8, atol=1e-10)
    if not sol.success:
        raise RuntimeError(f"integration failed: {sol.message}")
    return sol.y.T


def collaborative_jacobian(N, r_L, r_int, tau_p, r_ms) -> np.ndarray:
    """Jacobian of eq. (8) at its steady state, in the reduced coordinates (L, D, P)
    (NL = N - L - D - P removes the zero eigenvalue of conservation).

    Broadcasts like the other functions; the result has shape ``broadcast + (3, 3)``."""
    N, r_L, r_int, tau_p, r_ms = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (N, r_L, r_int, tau_p, r_ms))
    )
    occ = collaborative_steady_state(N, r_L, r_int, tau_p, r_ms)
    k = pair_rate(N, r_int)
    lost, pl = np.asarray(occ.DR_Lost), np.asarray(occ.PL)
    r_p = 1.0 / tau_p
    zero = np.zeros_like(N)
    rows = [
        [-r_L - r_ms - k * pl, -r_L, -r_L - k * lost],
        [r_ms, -r_p, zero],
        [zero, r_p, -r_ms],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def collaborative_eigenvalues(N, r_L, r_int, tau_p, r_ms) -> np.ndarray:
    """Eigenvalues of :func:`collaborative_jacobian`, shape ``broadcast + (3,)``; all real
    parts < 0 means the steady state is stable."""
    return np.linalg.eigvals(collaborative_jacobian(N, r_L, r_int, tau_p, r_ms))


def fixed_mode_eigenvalue(N, n_pl, r_L, r_int):
    """The single eigenvalue of eq. (1) (n_PL fixed): -(r_L + k n_PL), always negative."""
    return -(np.asarray(r_L, dtype=float) + pair_rate(N, r_int) * np.asarray(n_pl, dtype=float))
