"""The task suite: the paper's settings and the scenarios beyond it, each with a fixed
evaluation protocol (issue #14).

A :class:`Task` names a config (a preset and its overrides) and how a policy is scored on
it: how many runs, from which seed, on which measure (``steady``: the mean productivity
<Pi/N> over the last half of the episode, the mean-field comparison; ``episode``: over the
whole episode from the paper's start, where the start or the changes are the point). Every
run starts from the paper's start (all DR, zero error). ``sacrifice benchmark`` scores a
policy on every task of :data:`TASKS` and normalises each score between the paper's
adaptive rule (0) and the task's best reference (1); see :mod:`experiments.benchmark`.

A task's analytic reference (:meth:`Task.optimum`) is the mean-field optimum where the
closed forms hold for its config: ``exact`` when it is a steady state some strategy
reaches, not exact when it only bounds what any strategy can reach (changing regimes,
whose transients it skips). The ABM and spatial tasks have none: the mean-field model
does not describe them, and their best simulated baseline is the reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from . import analytic
from .config import SwarmConfig, make_config

METRICS = ("steady", "episode")
EVAL_SEED = 2027  # the suite's own seed: never a training, search or results seed
EVAL_RUNS = 64


@dataclass(frozen=True)
class Reference:
    """A task's analytic reference: its value and whether it is reachable (``exact``) or
    only an upper bound."""

    value: float
    exact: bool
    what: str


@dataclass(frozen=True)
class Task:
    """One task of the suite: a config and its evaluation protocol."""

    name: str
    scenario: str
    preset: str
    fields: dict = field(default_factory=dict)
    metric: str = "steady"
    runs: int = EVAL_RUNS
    seed: int = EVAL_SEED
    description: str = ""

    def __post_init__(self) -> None:
        if self.metric not in METRICS:
            raise ValueError(f"metric={self.metric!r} unknown; valid values: {list(METRICS)}")
        self.config  # a task whose config is invalid fails when it is defined

    @property
    def config(self) -> SwarmConfig:
        return make_config(self.preset, **self.fields)

    def optimum(self) -> Reference | None:
        """The mean-field reference of this task's config, or None where none applies."""
        c = self.config
        meanfield = (c.loss == "poisson" and c.interactions == "poisson"
                     and c.collaboration == "basic")
        if not meanfield or c.fails:  # no closed form counts robots that fail
            return None
        if c.heterogeneous:
            if c.r_int_schedule is not None or c.fix_noise > 0 or c.estimate_bias > 0 \
                    or c.estimate_noise > 0:
                return None
            # no closed form covers switching robots of different kinds; the better of the
            # two that do (fixed PLs chosen among the fastest-lost robots, individual
            # switching) is reached by a baseline, but a mix of both may do better
            fixed = analytic.heterogeneous_fixed_optimum(c.r_L_per_agent, c.r_int)[0]
            alone = analytic.heterogeneous_individual_productivity(c.r_L_per_agent,
                                                                   c.tau_p_per_agent)
            return Reference(max(fixed, alone), True, "the better of fixed modes and "
                             "individual switching for mixed robots (reached; not shown "
                             "to be the optimum over all rules)")
        if c.estimate_bias > 0 or c.estimate_noise > 0:
            # the closed forms assume robots that know when they are lost: the optimum of
            # the truth bounds what robots acting on estimates can reach
            value = float(analytic.analytic_optimum(c.N, c.r_L, c.r_int, c.tau_p).productivity)
            return Reference(value, False, "the analytic optimum of robots that know their "
                                           "error (a bound)")
        q = float(analytic.fix_success_probability(c.fix_noise, c.gamma_thresh))
        if c.r_int_schedule is not None:
            start = c.T / 2 if self.metric == "steady" else 0.0
            pieces = [(q * rate, seconds) for rate, seconds in c.r_int_pieces(start)]
            value = analytic.piecewise_optimum(c.N, c.r_L, c.tau_p, pieces)
            return Reference(value, False, "each regime's analytic optimum, weighted by its "
                                           "duration (no transients: a bound)")
        value = float(analytic.analytic_optimum(c.N, c.r_L, q * c.r_int, c.tau_p).productivity)
        what = "analytic optimum" if q == 1.0 else "analytic optimum at q r_int (noisy fixes)"
        return Reference(value, True, what)


_REGIMES_MF = ((0, 0.3), (500, 10.0), (1000, 0.3), (1500, 10.0))
_REGIMES_ABM = ((0, 3.0), (50, 30.0), (100, 3.0), (150, 30.0))
_MIXED_R_L = (0.25, 4.0)
_MIXED_TAU_P = (0.5, 2.0, 1.0)

TASKS: dict[str, Task] = {t.name: t for t in (
    # the paper's settings
    Task("paper.meanfield_r0.3", "paper", "meanfield", dict(r_int=0.3),
         description="Fig. 4's parameters below the crossover: individual switching is best"),
    Task("paper.meanfield_r1", "paper", "meanfield", dict(r_int=1.0),
         description="Fig. 4's parameters at the crossover"),
    Task("paper.meanfield_r3", "paper", "meanfield", dict(r_int=3.0),
         description="Fig. 4's parameters above the crossover: a pool of PLs is best"),
    Task("paper.abm_r10", "paper", "paper_abm",
         description="section 5's agent-based model at its default r_int = 10/s"),
    Task("paper.cylinder10", "paper", "cylinder10", metric="episode",
         description="section 6.2: ten walkers on the cylinder, scored on the whole episode"),
    # changing interaction regimes: r_int alternates between a sparse regime (individual
    # switching is best) and a dense one (a pool of PLs), each lasting 5 tau_p; scored on
    # the whole episode
    Task("regimes.meanfield", "regimes", "meanfield",
         dict(T=2000.0, r_int_schedule=_REGIMES_MF), metric="episode",
         description="r_int 0.3 <-> 10/s every 500 s (5 tau_p), T = 2000 s"),
    Task("regimes.abm", "regimes", "paper_abm", dict(r_int_schedule=_REGIMES_ABM),
         metric="episode", description="r_int 3 <-> 30/s every 50 s (5 tau_p), T = 200 s"),
    # noisy fixes: a correction leaves a half-normal residual error
    Task("noisy_fixes.meanfield", "noisy_fixes", "meanfield", dict(r_int=3.0, fix_noise=0.5),
         description="r_int = 3/s, residual scale 0.5 dp0: 31% of fixes leave a lost robot "
                     "lost, as if r_int were 2.1/s"),
    Task("noisy_fixes.abm", "noisy_fixes", "paper_abm", dict(fix_noise=0.3),
         description="residual scale 0.3 dp0: a fixed robot is lost sooner"),
    # estimated disorientation: the robots observe a biased, noisy estimate of their error
    Task("estimated.meanfield", "estimated", "meanfield",
         dict(r_int=1.0, estimate_bias=0.5, estimate_noise=0.2),
         description="drift factor exp(0.5 Z) per robot, noise 0.2 dp0 a step: lost robots "
                     "that do not know it, and false alarms"),
    Task("estimated.abm", "estimated", "paper_abm", dict(estimate_bias=0.3, estimate_noise=0.05),
         description="drift factor exp(0.3 Z) per robot, noise 0.05 dp0 a step"),
    # failures: robots fail for good and count as unproductive
    Task("failures.meanfield", "failures", "meanfield", dict(r_int=3.0, failure_rate=4e-4),
         description="r_int = 3/s, each robot fails at 4e-4/s: a third of the swarm by T"),
    Task("failures.abm_pls", "failures", "paper_abm",
         dict(failures=tuple((100.0, i) for i in range(6))), metric="episode",
         description="robots 0-5, the PLs of a fixed configuration, fail at 100 s"),
    # heterogeneous robots: good and poor navigators alternate (r_L / 4 and 4 r_L), and
    # re-localization takes half, twice or once tau_p in another pattern, so that who
    # should sacrifice depends on the robot (each robot observes its own two factors)
    Task("heterogeneous.meanfield", "heterogeneous", "meanfield",
         dict(r_int=3.0, r_L_factor=_MIXED_R_L * 15, tau_p_factor=_MIXED_TAU_P * 10),
         description="r_int = 3/s, robots alternately 4 times better and worse navigators "
                     "than tau_L = 25 s, PL_dagger 0.5, 2 or 1 tau_p: the PLs should be the "
                     "poor navigators"),
    Task("heterogeneous.abm", "heterogeneous", "paper_abm",
         dict(r_L_factor=_MIXED_R_L * 15, tau_p_factor=_MIXED_TAU_P * 10),
         description="section 5's model with the same mix of navigators and PL_dagger times"),
)}
"""Every task of the suite, by name."""


def task(name: str) -> Task:
    """The task called ``name``; a ``ValueError`` lists the valid names."""
    if name not in TASKS:
        raise ValueError(f"task {name!r} unknown; valid tasks: {sorted(TASKS)}")
    return TASKS[name]
