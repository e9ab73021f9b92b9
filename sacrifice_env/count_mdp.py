"""The best policy of all for the ``meanfield`` preset: an exact solver of its count MDP.

With memoryless loss, Poisson interactions, exponential PL_dagger and basic collaboration,
the counts (NL, L, D, P) of not-lost DRs, lost DRs, robots in PL_dagger and PLs form a
continuous-time Markov chain on the C(N + 3, 3) states with NL + L + D + P = N:

- NL -> L at rate r_L NL (a not-lost DR gets lost);
- L -> NL at rate k L P, k = 2 r_int / (N (N - 1)) (a lost DR meets a PL and is corrected);
- D -> P at rate D / tau_p (a PL_dagger ends).

A centralised controller that sees the counts may switch any robots at any moment (impulse
controls): NL -> D, L -> D and P -> NL, any number at once. It bounds every decentralised
policy from above, the learned ones and the paper's included. Its best long-run average of
NL / N is the optimal gain of an average-reward MDP, solved here by policy iteration on the
uniformised chain (the jump rates divided by a constant Lambda above every state's total
rate), each policy evaluated with scipy's sparse solver. Acting only at jumps loses nothing:
between jumps the counts, hence the best action, do not change.

Policies can be multichain here (a policy that never switches keeps every PL count apart),
so each one is evaluated with a teleport of probability 1e-12 a step to one state, which
makes every policy unichain and moves its gain by that order only.

The certificate: for any vector h, the Bellman operator T of the exact chain gives
``Lambda min(T h - h) <= g* <= Lambda max(T h - h)`` for the optimal gain g* from every
state (monotonicity of T; no unichain assumption). The solver reports both ends, computed
from the last policy's bias; when they are further apart than the tolerance, relative
value iteration from that bias narrows them.

A decision maps the counts before it to the counts after it (the post-decision state).
The reachable set is searched in three sweeps of running maxima along the three moves
(first PLs back to DR, then lost DRs to PL_dagger, then not-lost DRs to PL_dagger), so one
improvement step costs O(N x states), not O(states x actions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from .analytic import pair_rate

MAX_STATES = 2_000_000
TELEPORT = 1e-12  # C(N + 3, 3): N = 225 is about this many
# the three moves, as changes of (NL, L, D, P)
MOVES = {"pl_to_dr": (1, 0, 0, -1), "lost_to_pd": (0, -1, 1, 0), "dr_to_pd": (-1, 0, 1, 0)}


@dataclass(frozen=True)
class CountMDPSolution:
    """The optimum of the count MDP and the policy that attains it."""

    N: int
    r_L: float
    r_int: float
    tau_p: float
    gain: float
    """optimal long-run <Pi/N> (the middle of the certified interval)"""
    lower: float
    upper: float
    """certified bounds on the optimal gain from every state"""
    states: np.ndarray
    """(S, 4) counts (NL, L, D, P) of every state"""
    policy: np.ndarray
    """(S,) index of the post-decision state chosen in each state (itself: no switch)"""
    iterations: int
    """policy-iteration steps (plus value-iteration sweeps, if any were needed)"""

    def action(self, NL: int, L: int, D: int, P: int) -> tuple[int, int, int, int]:
        """The counts right after the optimal decision in (NL, L, D, P)."""
        return tuple(int(v) for v in self.states[self.policy[_index(self.N, NL, L, D)]])


def count_states(N: int) -> np.ndarray:
    """(S, 4) every (NL, L, D, P) with sum N, in lexicographic order of (NL, L, D)."""
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N={N!r} out of range: must be an int >= 1")
    S = math.comb(N + 3, 3)
    if S > MAX_STATES:
        raise ValueError(f"N={N} gives {S:,} count states, more than the {MAX_STATES:,} this "
                         f"solver holds in memory (about {S * 200 / 2**30:.1f} GiB): use N <= 225")
    n, l, d = np.meshgrid(*(np.arange(N + 1),) * 3, indexing="ij")
    keep = n + l + d <= N
    n, l, d = n[keep], l[keep], d[keep]
    return np.stack([n, l, d, N - n - l - d], axis=1).astype(np.int64)


def _index(N: int, NL, L, D):
    """Index of the state (NL, L, D, N - NL - L - D) in :func:`count_states` order."""
    NL, L, D = (np.asarray(v, dtype=np.int64) for v in (NL, L, D))
    # states before NL = a: those with a smaller NL; then smaller L; then smaller D
    m = N - NL  # robots left for L + D + P
    before_nl = math.comb(N + 3, 3) - _tetra(m)
    before_l = _tri(m) - _tri(m - L)
    return before_nl + before_l + D


def _tri(m):
    """Pairs (L, D) with L + D <= m (and of (L, D, P) with sum m): C(m + 2, 2)."""
    m = np.asarray(m, dtype=np.int64)
    return (m + 1) * (m + 2) // 2


def _tetra(m):
    """Triples (L, D, P) with sum at most m: C(m + 3, 3)."""
    m = np.asarray(m, dtype=np.int64)
    return (m + 1) * (m + 2) * (m + 3) // 6


class CountMDP:
    """The uniformised count MDP of one (N, r_L, r_int, tau_p)."""

    def __init__(self, N: int, r_L: float, r_int: float, tau_p: float) -> None:
        for name, value in (("r_L", r_L), ("tau_p", tau_p)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r} out of range: must be a finite float > 0")
        if not (math.isfinite(r_int) and r_int >= 0):
            raise ValueError(f"r_int={r_int!r} out of range: must be a finite float >= 0")
        self.N, self.r_L, self.r_int, self.tau_p = int(N), float(r_L), float(r_int), float(tau_p)
        self.states = count_states(N)
        n, l, d, p = self.states.T
        S = len(self.states)
        k = float(pair_rate(N, r_int)) if N > 1 else 0.0
        rates = (r_L * n, k * l * p, d / tau_p)
        targets = (_index(N, n - 1, l + 1, d), _index(N, n + 1, l - 1, d),
                   _index(N, n, l, d - 1))
        total = rates[0] + rates[1] + rates[2]
        # a little above the largest total rate, so that every state keeps a self-loop (the
        # uniformised chain is then aperiodic and value iteration converges)
        self.Lambda = 1.05 * float(total.max()) + 1e-12
        rows, cols, vals = [np.arange(S)], [np.arange(S)], [1.0 - total / self.Lambda]
        for rate, target in zip(rates, targets):
            on = rate > 0
            rows.append(np.nonzero(on)[0])
            cols.append(target[on])
            vals.append(rate[on] / self.Lambda)
        self.P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                               shape=(S, S))
        self.reward = n / (N * self.Lambda)  # per uniformised step
        # the neighbour along each move (-1 where the move is impossible) and the order in
        # which running maxima along it are taken (the source of a move first)
        self._moves = []
        for move in ("dr_to_pd", "lost_to_pd", "pl_to_dr"):
            dn, dl, dd, dp = MOVES[move]
            source = {"dr_to_pd": n, "lost_to_pd": l, "pl_to_dr": p}[move]
            nbr = np.where(source > 0, _index(N, n + dn, l + dl, d + dd), -1)
            order = [np.nonzero(source == j)[0] for j in range(1, N + 1)]
            self._moves.append((nbr, order))

    def best_decision(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each state, the best value of W over its reachable post-decision states and
        the state attaining it (ties go to fewer switches)."""
        best, arg = W.copy(), np.arange(len(W))
        # composition of moves in the order pl_to_dr, lost_to_pd, dr_to_pd: the running
        # maxima are built innermost first
        for nbr, order in self._moves:
            for rows in order:  # states with 1, 2, ... robots that can make this move
                if rows.size == 0:
                    continue
                other = nbr[rows]
                better = best[other] > best[rows] + 1e-15 * np.abs(best[rows])
                idx = rows[better]
                best[idx] = best[other[better]]
                arg[idx] = arg[other[better]]
        return best, arg

    def evaluate(self, policy: np.ndarray, teleport: float = 0.0
                 ) -> tuple[float, np.ndarray] | None:
        """Gain (per uniformised step) and bias of a unichain policy, normalised by
        h = 0 at the post-decision state of state 0; None when the linear system is
        singular or its solution fails the equations (a multichain policy)."""
        S = len(policy)
        Pp = self.P[policy]
        ref = int(policy[0])
        if teleport:
            # every policy unichain: with probability ``teleport`` a step goes to ref
            Pp = (1.0 - teleport) * Pp + sp.csr_matrix(
                (np.full(S, teleport), (np.arange(S), np.full(S, ref))), shape=(S, S))
        A = (sp.identity(S, format="csr") - Pp).tolil()
        A[:, ref] = np.ones((S, 1))  # the unknown h[ref] = 0 is replaced by the gain
        rhs = self.reward[policy]
        with np.errstate(all="ignore"):
            try:
                x = spsolve(A.tocsc(), rhs)
            except RuntimeError:
                return None
        if not np.all(np.isfinite(x)):
            return None
        g = float(x[ref])
        h = x.copy()
        h[ref] = 0.0
        # a singular system can still return numbers: check the equations
        if np.max(np.abs(h + g - rhs - Pp @ h)) > 1e-9 * max(1.0, np.max(np.abs(h))):
            return None
        return g, h

    def bellman(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T h and its maximising post-decision states."""
        return self.best_decision(self.reward + self.P @ h)

    def solve(self, tol: float = 1e-8, max_iter: int = 200, max_sweeps: int = 100_000
              ) -> CountMDPSolution:
        """Policy iteration from individual switching, then the certificate, narrowed by
        relative value iteration until the bounds are within ``tol`` (or ``max_sweeps``)."""
        n, l, d, p = self.states.T
        # individual switching: PLs back to DR, lost DRs to PL_dagger, at once
        policy = _index(self.N, n + p, np.zeros_like(l), d + l)
        iterations = 0
        h = np.zeros(len(policy))
        for iterations in range(1, max_iter + 1):
            # a tiny teleport to one state makes every policy unichain, so that each has
            # one gain and a bias; it moves the gain by O(teleport) only, and the
            # certificate below is computed on the exact chain
            evaluated = self.evaluate(policy, teleport=TELEPORT)
            if evaluated is None:
                break
            _, h = evaluated
            W = self.reward + (1.0 - TELEPORT) * (self.P @ h)
            best, arg = self.best_decision(W)
            keep = W[policy] >= best - 1e-13 * max(1.0, float(np.max(np.abs(best))))
            new = np.where(keep, policy, arg)
            if np.array_equal(new, policy):
                break
            policy = new
        Th, arg = self.bellman(h)
        lower, upper = _bounds(Th - h)
        sweeps = 0
        while (upper - lower) * self.Lambda > tol and sweeps < max_sweeps:
            h = Th - Th[0]
            Th, arg = self.bellman(h)
            lower, upper = _bounds(Th - h)
            sweeps += 1
        if sweeps:
            policy = arg
        lo, hi = lower * self.Lambda, upper * self.Lambda
        return CountMDPSolution(N=self.N, r_L=self.r_L, r_int=self.r_int, tau_p=self.tau_p,
                                gain=0.5 * (lo + hi), lower=lo, upper=hi, states=self.states,
                                policy=policy, iterations=iterations + sweeps)

    def policy_gain(self, policy: np.ndarray, start: tuple[int, int, int, int]) -> float:
        """Long-run <Pi/N> of a (possibly multichain) policy from one start state: the
        stationary distribution of the recurrent class its chain reaches from there, which
        must be unique (an error otherwise)."""
        Pp = self.P[policy].tocsr()
        S = len(policy)
        start_i = int(_index(self.N, *start[:3]))
        seen = np.zeros(S, dtype=bool)
        frontier = np.array([start_i])
        seen[start_i] = True
        while frontier.size:
            nxt = np.unique(Pp[frontier].indices)
            nxt = nxt[~seen[nxt]]
            seen[nxt] = True
            frontier = nxt
        reach = np.nonzero(seen)[0]
        sub = Pp[reach][:, reach]
        n_comp, labels = sp.csgraph.connected_components(sub, directed=True, connection="strong")
        # closed classes: no probability leaves them
        closed = [c for c in range(n_comp)
                  if not (sub[labels == c][:, labels != c].sum() > 0)]
        if len(closed) != 1:
            raise ValueError(f"the policy reaches {len(closed)} recurrent classes from {start}")
        members = reach[labels == closed[0]]
        Q = (Pp[members][:, members] - sp.identity(len(members))).T.tolil()
        Q[0, :] = np.ones(len(members))
        rhs = np.zeros(len(members))
        rhs[0] = 1.0
        pi = spsolve(Q.tocsc(), rhs)
        # the reward is earned in the post-decision state, as in the Bellman operator
        return float(pi @ (self.states[policy[members], 0] / self.N))


def _bounds(diff: np.ndarray) -> tuple[float, float]:
    return float(diff.min()), float(diff.max())


def certified_optimum(N: int, r_L: float, r_int: float, tau_p: float,
                      tol: float = 1e-10) -> CountMDPSolution:
    """The optimal long-run <Pi/N> over all centralised policies of the count MDP, with
    certified bounds (see the module doc)."""
    return CountMDP(N, r_L, r_int, tau_p).solve(tol=tol)
