"""Typed, validated configuration of a swarm, and the named presets.

Every field carries the symbol the paper uses (arXiv 2411.09493). Times are in seconds,
rates in 1/s, distances (``dp0``) in metres. A :class:`SwarmConfig` is frozen and checked
when it is built: a bad value raises ``ValueError`` naming the field, the value and the
allowed range. Build one through :func:`make_config`, which starts from a preset, applies
keyword overrides, and accepts the times ``tau_L`` / ``tau_int`` in place of the rates.

Quantities that follow from the fields (``tau_L``, ``r_p``, step counts, the error at the
lost threshold) are properties, so they can never disagree with the fields.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Integral, Real
from pathlib import Path
from typing import Any

from . import memory

# Ranges beyond which float32 state overflows or underflows: dp0 in metres (gamma divides
# the error by it), gamma_thresh (the error threshold is dp0 * -log(1 - gamma_thresh)),
# tau_p in seconds (the PL_dagger progress adds dt / tau_p a step).
DP0_RANGE = (1e-6, 1e6)
GAMMA_THRESH_RANGE = (1e-6, 1.0 - 1e-6)
TAU_P_RANGE = (1e-6, 1e12)
# fix_noise in units of dp0: beyond it a fix leaves gamma at 1 in float32 anyway
FIX_NOISE_MAX = 100.0
# estimate_bias (a log-normal sigma) and estimate_noise (in dp0): beyond 10 the estimate
# carries nothing (exp(10 Z) overflows float32 for |Z| > 8.8)
ESTIMATE_MAX = 10.0
# failure_rate, 1/s: beyond it every robot fails within a millisecond
FAILURE_RATE_MAX = 1e3
# r_L_factor and tau_p_factor: robots four orders of magnitude apart are not one swarm's
FACTOR_RANGE = (0.01, 100.0)

LOSS_MODELS = ("deterministic", "poisson", "drift")
INTERACTION_MODELS = ("periodic", "poisson", "spatial")
PLACEMENTS = ("random", "identity")
COLLABORATIONS = ("basic", "smart")
PL_DAGGER_DURATIONS = ("deterministic", "exponential")
REWARDS = ("team", "individual")
INITIAL_STATES = ("paper", "random")

# Most interaction events one step may hold on average; beyond it the per-step event
# tensors (B x events) and the int16 window counters stop making sense: lower dt instead.
MAX_EVENTS_PER_STEP = 10_000.0
# Step counters are float32 in the core, exact up to 2**24.
MAX_STEPS = 2**24


@dataclass(frozen=True)
class SwarmConfig:
    """One swarm scenario. See :func:`make_config` for presets and the ``tau_*`` aliases."""

    N: int = 30
    """Number of robots (>= 2)."""
    dt: float = 0.02
    """Simulation step in seconds."""
    T: float = 200.0
    """Episode length in seconds (a whole number of steps); the episode truncates at T."""
    gamma_thresh: float = 0.4
    """Disorientation threshold: a dead reckoner with gamma > gamma_thresh is lost."""
    dp0: float | tuple[float, ...] = 1.0
    """Characteristic localization error delta p_0 in metres: one value, or one per robot."""
    loss: str = "deterministic"
    """Error growth: "deterministic" (lost exactly tau_L after a correction) or "poisson"
    (lost at rate r_L, memoryless)."""
    r_L: float = 1 / 3.46
    """Rate of getting lost, 1/s (tau_L = 1/r_L)."""
    interactions: str = "periodic"
    """Interaction schedule: "periodic" (one swarm-wide event every tau_int) or "poisson"
    (events at rate r_int)."""
    r_int: float = 10.0
    """Swarm-wide interaction-event rate, 1/s (tau_int = 1/r_int); 0 means no interactions."""
    collaboration: str = "smart"
    """"basic": a PL corrects only lost dead reckoners; "smart": every dead reckoner."""
    tau_p: float = 10.0
    """Re-localization penalty: mean time spent in PL_dagger, seconds."""
    pl_dagger: str = "deterministic"
    """PL_dagger duration: exactly tau_p ("deterministic") or exponential with mean tau_p."""
    tau_window: float | None = None
    """Window of the observed interaction rates, seconds; None means 2 * tau_p."""
    initial_pl: int | tuple[int, ...] = 0
    """Robots that start as PL: a count (robots 0..n-1) or a tuple of robot indices."""
    reward: str = "team"
    """"team": every robot gets the swarm's productivity; "individual": its own."""
    # --- reset distributions (for training; every evaluation in the project uses the
    # paper's start and the config's r_int)
    initial_state: str = "paper"
    """Start of every episode. "paper": the robots of ``initial_pl`` are PL, the others DR
    with zero error. "random": drawn per swarm at every reset: a number of PLs uniform on
    0 .. round(random_pl_max * N) (which robots, uniformly at random; ``initial_pl`` is
    then ignored), and each DR lost with a probability drawn per swarm uniformly on [0, 1]
    (a not-lost DR under deterministic loss starts at a uniform point of its tau_L; under
    drift loss the errors start at zero, since a replayed trajectory has no history)."""
    random_pl_max: float = 0.5
    """Largest fraction of PLs of the "random" initial state (in [0, 1])."""
    r_int_range: tuple[float, float] | tuple[tuple[float, float], ...] | None = None
    """Domain randomisation of the interaction rate: (low, high) in 1/s; every reset draws
    each swarm's r_int log-uniformly from it, replacing ``r_int``. Several (low, high)
    pairs give a mixture: each swarm picks one of them with equal probability, then draws
    log-uniformly inside it, so that ((0.01, 100), (0.2, 3)) spans the whole range and puts
    half the swarms in [0.2, 3]. Well-mixed interactions only (``periodic`` or
    ``poisson``). None: every swarm has ``r_int``."""
    r_int_schedule: tuple[tuple[float, float], ...] | None = None
    """Changing interaction regimes (beyond the paper): a piecewise-constant r_int over the
    episode, as (start, rate) pairs in seconds and 1/s, the first starting at 0 and the
    starts increasing; each rate holds until the next start (the last until T), replacing
    ``r_int``. Well-mixed interactions only. Periodic events keep their phase across a
    change: an event falls wherever the expected count since t = 0 reaches a whole number.
    None: one rate for the whole episode."""
    fix_noise: float = 0.0
    """Noisy fixes (beyond the paper): a PL's correction leaves the corrected robot a
    residual error |Z| * fix_noise * dp0, Z standard normal (a half-normal of scale
    fix_noise * dp0, metres), in place of the error it had. The dead reckoning error then
    grows on top of it. Switching back from PL and ending PL_dagger stay exact. 0: every
    fix is perfect, as in the paper."""
    estimate_bias: float = 0.0
    """Estimated disorientation (beyond the paper; partial observability): each robot knows
    its drift rate only up to a factor m = exp(estimate_bias * Z), Z standard normal, drawn
    per robot at every reset, so it estimates its error as m |delta p| and the estimate's
    error grows with the error itself, since the last fix. 0: m = 1."""
    estimate_noise: float = 0.0
    """Measurement noise of the error estimate: each step adds a normal error of this
    standard deviation times dp0 (metres) to m |delta p|; the estimate is clipped at 0.
    The observation's ``gamma`` and ``lost`` come from the estimate, everything else
    (productivity, rewards, ``infos`` states, the dynamics) from the true error. 0: none."""
    failure_rate: float = 0.0
    """Failures (beyond the paper): each working robot fails for good at this rate, 1/s
    (memoryless). A failed robot keeps its mode but no longer acts, interacts or works: the
    team productivity counts it as unproductive (the swarm still has N robots). 0: none."""
    failures: tuple[tuple[float, int], ...] = ()
    """Scheduled failures: (time, robot) pairs, seconds and robot index; the robot fails at
    the end of the step that reaches the time (0 < time <= T), each robot at most once."""
    r_L_factor: tuple[float, ...] | None = None
    """Heterogeneous robots (beyond the paper): robot i gets lost at rate
    r_L * r_L_factor[i] (under deterministic loss, tau_L / r_L_factor[i] after a fix), N
    factors in [0.01, 100]. Not with loss="drift", whose errors come from the trajectories.
    A config with this or ``tau_p_factor`` adds each robot's two factors to its observation
    (the columns of ``TYPE_FIELDS``, 1 where a factor is not given): a robot knows its own
    navigation and re-localization, as it knows its dp0. None: every robot has r_L."""
    tau_p_factor: tuple[float, ...] | None = None
    """Heterogeneous robots: robot i's PL_dagger lasts tau_p * tau_p_factor[i] (its mean,
    under exponential durations), N factors in [0.01, 100]. The interaction window (2 tau_p
    when ``tau_window`` is None) stays one for the swarm. None: every robot has tau_p."""
    # --- observations beyond the paper's, appended after its columns (and TYPE_FIELDS)
    observe_corrective: bool = False
    """Add ``rate_corrective``: the robot's meetings, while it is a DR, with a PL, per
    second over the same window as the other rates. The paper's effective rate also
    counts a DR's meetings with PL_dagger robots, which correct no one, and a robot's
    window keeps what it counted in its other modes; this count is only the meetings that
    could have corrected it. False: the paper's columns only."""
    tau_memory: float | None = None
    """Add ``rate_all_memory``: the robot's rate of all interactions averaged with an
    exponential memory of this time constant, seconds, weighted over the time since reset
    (the average of the rate so far while t << tau_memory). A longer view of the
    interaction rate than the window gives, without a longer window for the other rates.
    None: no such column."""
    memory_gossip: bool = False
    """With ``tau_memory``: two robots that meet also share their memories, each taking
    the mean of the two (a robot with several meetings in one step the mean of its own
    and its partners' memories), after the step's own counts enter them. The swarm then
    averages its robots' estimates of r_int instead of each robot keeping its own; the
    dynamics are unchanged, as under ``tau_memory`` alone. False: each robot's memory is
    its own meetings only."""
    # --- the spatial model (paper section 6); read only by the "drift" loss and "spatial"
    # interactions, which replay the robots' trajectories on a cylinder
    trajectories: str | None = None
    """Trajectory dataset: a built-in name ("cylinder10", "formation3") or the path of a
    file in the format of :mod:`sacrifice_env.trajectories`. Needs N robots and the step dt."""
    placement: str = "random"
    """Where each run puts the trajectories: "random" rotates each robot's trajectory about
    the cylinder's axis by a uniform angle and shifts it along the axis by a uniform amount
    that keeps it on the cylinder, drawn at every reset (paper section 6.2); "identity"
    replays them as recorded."""
    sensor_height: float = 0.03
    """Height of a robot's sensor above the surface, metres (line of sight runs between
    sensors and must not cut through the cylinder)."""
    sensing_range: float = 0.5
    """Longest distance between two sensors at which robots can detect each other, metres."""
    body_radius: float = 0.01
    """Radius of the sphere around a robot's sensor that blocks others' line of sight, metres."""
    detection_rate: float = 2.0
    """Rate at which a pair in line of sight interacts, 1/s (at most one event per step)."""
    comm_off: tuple[tuple[float, float], ...] = ()
    """Communication breaks: (start, end) windows in seconds during which nobody interacts
    (paper section 6.1 switches communication off at 50 s)."""
    preset: str | None = None
    """Name of the preset this config started from (a record; it changes nothing)."""

    def __post_init__(self) -> None:
        _check_int(self, "N", low=2)
        _check_real(self, "dt", low=0.0, low_open=True)
        _check_real(self, "T", low=0.0, low_open=True)
        if self.T < self.dt:
            raise ValueError(f"T={self.T!r} out of range: must be >= dt={self.dt!r}")
        ratio = self.T / self.dt
        if abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
            raise ValueError(
                f"T={self.T!r} out of range: must be a whole number of steps dt={self.dt!r}"
            )
        if ratio > MAX_STEPS:
            raise ValueError(f"T={self.T!r} out of range: T / dt must be <= {MAX_STEPS} steps")
        # bounds that keep gamma, the error threshold and the PL_dagger progress finite
        # in float32 (issue #12 found inf and NaN beyond them)
        _check_real(self, "gamma_thresh", low=GAMMA_THRESH_RANGE[0], high=GAMMA_THRESH_RANGE[1])
        self._check_dp0()
        _check_choice(self, "loss", LOSS_MODELS)
        _check_real(self, "r_L", low=0.0, low_open=True)
        _check_choice(self, "interactions", INTERACTION_MODELS)
        _check_real(self, "r_int", low=0.0)
        if self.r_int * self.dt > MAX_EVENTS_PER_STEP:
            raise ValueError(
                f"r_int={self.r_int!r} out of range: r_int * dt must be <= "
                f"{MAX_EVENTS_PER_STEP:g} events per step (lower dt)"
            )
        _check_choice(self, "collaboration", COLLABORATIONS)
        _check_real(self, "tau_p", low=TAU_P_RANGE[0], high=TAU_P_RANGE[1])
        _check_choice(self, "pl_dagger", PL_DAGGER_DURATIONS)
        if self.tau_window is not None:
            _check_real(self, "tau_window", low=0.0, low_open=True)
            if self.tau_window < self.dt:
                raise ValueError(
                    f"tau_window={self.tau_window!r} out of range: must be >= dt={self.dt!r}"
                )
        if not isinstance(self.observe_corrective, bool):
            raise ValueError(f"observe_corrective={self.observe_corrective!r} out of range: "
                             f"must be True or False")
        if self.tau_memory is not None:
            _check_real(self, "tau_memory", low=0.0, low_open=True)
            if self.tau_memory < self.dt:
                raise ValueError(
                    f"tau_memory={self.tau_memory!r} out of range: must be >= dt={self.dt!r}"
                )
        if not isinstance(self.memory_gossip, bool):
            raise ValueError(f"memory_gossip={self.memory_gossip!r} out of range: "
                             f"must be True or False")
        if self.memory_gossip and self.tau_memory is None:
            raise ValueError("memory_gossip=True shares the robots' memories of their "
                             "interaction rate: give tau_memory too")
        self._check_initial_pl()
        _check_choice(self, "reward", REWARDS)
        _check_choice(self, "initial_state", INITIAL_STATES)
        _check_real(self, "random_pl_max", low=0.0, high=1.0)
        self._check_r_int_range()
        self._check_r_int_schedule()
        _check_real(self, "fix_noise", low=0.0, high=FIX_NOISE_MAX)
        _check_real(self, "estimate_bias", low=0.0, high=ESTIMATE_MAX)
        _check_real(self, "estimate_noise", low=0.0, high=ESTIMATE_MAX)
        _check_real(self, "failure_rate", low=0.0, high=FAILURE_RATE_MAX)
        self._check_failures()
        self._check_factor("r_L_factor")
        self._check_factor("tau_p_factor")
        if self.r_L_factor is not None and self.loss == "drift":
            raise ValueError("r_L_factor needs a loss model with a rate (deterministic or "
                             "poisson); loss='drift' takes its errors from the trajectories")
        self._check_spatial()
        memory.check_config(self)
        if self.preset is not None and self.preset not in PRESETS:
            raise ValueError(f"preset={self.preset!r} unknown; valid presets: {sorted(PRESETS)}")

    def _check_dp0(self) -> None:
        value = self.dp0
        if isinstance(value, Sequence) and not isinstance(value, str):
            values = tuple(value)
            if len(values) != self.N:
                raise ValueError(
                    f"dp0 has {len(values)} values: must be one float or exactly N={self.N}"
                )
            for i, v in enumerate(values):
                if not _is_real(v) or not DP0_RANGE[0] <= v <= DP0_RANGE[1]:
                    raise ValueError(f"dp0[{i}]={v!r} out of range: must be a finite float in "
                                     f"[{DP0_RANGE[0]:g}, {DP0_RANGE[1]:g}] metres")
            object.__setattr__(self, "dp0", tuple(float(v) for v in values))
        else:
            _check_real(self, "dp0", low=DP0_RANGE[0], high=DP0_RANGE[1])

    def _check_initial_pl(self) -> None:
        value = self.initial_pl
        if isinstance(value, Sequence) and not isinstance(value, str):
            indices = tuple(value)
            for i in indices:
                if not _is_int(i) or not 0 <= i < self.N:
                    raise ValueError(
                        f"initial_pl index {i!r} out of range: must be an int in [0, {self.N - 1}]"
                    )
            if len(set(indices)) != len(indices):
                raise ValueError(f"initial_pl={indices!r} repeats a robot index")
            object.__setattr__(self, "initial_pl", tuple(sorted(int(i) for i in indices)))
        else:
            _check_int(self, "initial_pl", low=0, high=self.N)

    def _check_r_int_range(self) -> None:
        value = self.r_int_range
        if value is None:
            return
        several = (isinstance(value, Sequence) and not isinstance(value, str) and len(value) > 0
                   and all(isinstance(v, Sequence) and not isinstance(v, str) for v in value))
        pairs = value if several else (value,)
        for pair in pairs:
            ok = isinstance(pair, Sequence) and not isinstance(pair, str) and len(pair) == 2
            ok = ok and all(_is_real(v) and math.isfinite(v) for v in pair)
            if not ok or not 0 < pair[0] <= pair[1]:
                raise ValueError(
                    f"r_int_range={value!r} out of range: must be (low, high) finite rates with "
                    "0 < low <= high, 1/s, or a sequence of such pairs"
                )
            if pair[1] * self.dt > MAX_EVENTS_PER_STEP:
                raise ValueError(
                    f"r_int_range={value!r} out of range: high * dt must be <= "
                    f"{MAX_EVENTS_PER_STEP:g} events per step (lower dt)"
                )
        if self.interactions == "spatial":
            raise ValueError(
                "r_int_range applies to well-mixed interactions only; this config has "
                "interactions='spatial', where robots meet by line of sight"
            )
        pairs = tuple((float(low), float(high)) for low, high in pairs)
        object.__setattr__(self, "r_int_range", pairs if several else pairs[0])

    def _check_r_int_schedule(self) -> None:
        value = self.r_int_schedule
        if value is None:
            return
        form = ("must be a non-empty sequence of (start, rate) pairs: starts in seconds, "
                "the first 0, increasing and below T; rates finite floats >= 0, 1/s")
        if isinstance(value, str) or not isinstance(value, Sequence) or len(value) == 0:
            raise ValueError(f"r_int_schedule={value!r} out of range: {form}")
        pieces = []
        for i, piece in enumerate(value):
            ok = isinstance(piece, Sequence) and not isinstance(piece, str) and len(piece) == 2
            ok = ok and all(_is_real(v) and math.isfinite(v) for v in piece)
            if not ok:
                raise ValueError(f"r_int_schedule[{i}]={piece!r} out of range: {form}")
            start, rate = float(piece[0]), float(piece[1])
            previous = pieces[-1][0] if pieces else None
            if (i == 0 and start != 0.0) or (previous is not None and start <= previous) \
                    or start >= self.T:
                raise ValueError(f"r_int_schedule[{i}]={piece!r} out of range: the first "
                                 f"start must be 0, each later one above the one before, "
                                 f"all below T={self.T!r} s")
            if rate < 0.0 or rate * self.dt > MAX_EVENTS_PER_STEP:
                raise ValueError(
                    f"r_int_schedule[{i}]={piece!r} out of range: its rate must be a finite "
                    f"float in [0, {MAX_EVENTS_PER_STEP / self.dt:g}] 1/s (rate * dt <= "
                    f"{MAX_EVENTS_PER_STEP:g} events per step; lower dt)"
                )
            pieces.append((start, rate))
        if self.r_int_range is not None:
            raise ValueError("give r_int_schedule or r_int_range, not both")
        if self.interactions == "spatial":
            raise ValueError(
                "r_int_schedule applies to well-mixed interactions only; this config has "
                "interactions='spatial', where robots meet by line of sight"
            )
        object.__setattr__(self, "r_int_schedule", tuple(pieces))

    def _check_failures(self) -> None:
        value = self.failures
        form = "must be a sequence of (time, robot) pairs, 0 < time <= T seconds"
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ValueError(f"failures={value!r} out of range: {form}")
        checked = []
        for i, pair in enumerate(value):
            ok = isinstance(pair, Sequence) and not isinstance(pair, str) and len(pair) == 2
            if not ok or not _is_real(pair[0]) or not math.isfinite(pair[0]) \
                    or not 0 < pair[0] <= self.T:
                raise ValueError(f"failures[{i}]={pair!r} out of range: {form} (T={self.T!r})")
            if not _is_int(pair[1]) or not 0 <= pair[1] < self.N:
                raise ValueError(f"failures[{i}]={pair!r} out of range: the robot must be an "
                                 f"int in [0, {self.N - 1}]")
            checked.append((float(pair[0]), int(pair[1])))
        robots = [r for _, r in checked]
        if len(set(robots)) != len(robots):
            raise ValueError(f"failures={value!r}: a robot fails at most once")
        object.__setattr__(self, "failures", tuple(sorted(checked)))

    def _check_factor(self, name: str) -> None:
        value = getattr(self, name)
        if value is None:
            return
        low, high = FACTOR_RANGE
        if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != self.N:
            raise ValueError(f"{name}={value!r} out of range: must be None or exactly N={self.N} "
                             f"factors in [{low:g}, {high:g}]")
        for i, v in enumerate(value):
            if not _is_real(v) or not low <= v <= high:
                raise ValueError(f"{name}[{i}]={v!r} out of range: must be a finite float in "
                                 f"[{low:g}, {high:g}]")
            if name == "tau_p_factor" and not TAU_P_RANGE[0] <= self.tau_p * v <= TAU_P_RANGE[1]:
                raise ValueError(f"tau_p_factor[{i}]={v!r} out of range: tau_p * factor must be "
                                 f"in [{TAU_P_RANGE[0]:g}, {TAU_P_RANGE[1]:g}] s")
        object.__setattr__(self, name, tuple(float(v) for v in value))

    @property
    def heterogeneous(self) -> bool:
        """True when robots differ in r_L or tau_p (``r_L_factor`` or ``tau_p_factor``)."""
        return self.r_L_factor is not None or self.tau_p_factor is not None

    @property
    def r_L_per_agent(self) -> tuple[float, ...]:
        """Each robot's rate of getting lost, 1/s."""
        factors = self.r_L_factor or (1.0,) * self.N
        return tuple(self.r_L * f for f in factors)

    @property
    def tau_p_per_agent(self) -> tuple[float, ...]:
        """Each robot's PL_dagger duration (mean, under exponential durations), seconds."""
        factors = self.tau_p_factor or (1.0,) * self.N
        return tuple(self.tau_p * f for f in factors)

    @property
    def obs_fields(self) -> tuple[str, ...]:
        """The columns of this config's observations: ``OBS_FIELDS``, then ``TYPE_FIELDS``
        for heterogeneous robots, then ``rate_corrective`` and ``rate_all_memory`` where
        ``observe_corrective`` and ``tau_memory`` ask for them."""
        return observation_fields(self.heterogeneous, self.observe_corrective,
                                  self.tau_memory is not None)

    @property
    def obs_dim(self) -> int:
        """Length of one robot's observation, ``len(obs_fields)``."""
        return len(self.obs_fields)

    @property
    def fails(self) -> bool:
        """True when robots can fail (``failure_rate`` or ``failures``)."""
        return self.failure_rate > 0 or bool(self.failures)

    @property
    def max_r_int(self) -> float:
        """The largest swarm-wide interaction rate any swarm of this config can have, 1/s."""
        if self.r_int_schedule is not None:
            return max(rate for _, rate in self.r_int_schedule)
        if self.r_int_range is None:
            return self.r_int
        return max(self.r_int, *(high for _, high in self.r_int_ranges))

    @property
    def r_int_ranges(self) -> tuple[tuple[float, float], ...]:
        """``r_int_range`` as a tuple of (low, high) pairs, one for a single range; empty
        when there is none."""
        value = self.r_int_range
        if value is None:
            return ()
        return value if isinstance(value[0], tuple) else (value,)

    def r_int_pieces(self, start: float = 0.0, end: float | None = None):
        """The rates of [start, end] seconds (default to T) as (rate, seconds) pairs: the
        schedule's pieces cut to the span, or ``r_int`` for all of it."""
        end = self.T if end is None else end
        if self.r_int_schedule is None:
            return ((self.r_int, end - start),)
        starts = [s for s, _ in self.r_int_schedule] + [math.inf]
        out = []
        for (s, rate), nxt in zip(self.r_int_schedule, starts[1:]):
            seconds = min(nxt, end) - max(s, start)
            if seconds > 0:
                out.append((rate, seconds))
        return tuple(out)

    def _check_spatial(self) -> None:
        _check_choice(self, "placement", PLACEMENTS)
        _check_real(self, "sensor_height", low=0.0, low_open=True)
        _check_real(self, "sensing_range", low=0.0, low_open=True)
        _check_real(self, "body_radius", low=0.0)
        _check_real(self, "detection_rate", low=0.0)
        windows = self.comm_off
        if isinstance(windows, str) or not isinstance(windows, Sequence):
            raise ValueError(f"comm_off={windows!r}: must be a sequence of (start, end) pairs")
        checked = []
        for w in windows:
            ok = isinstance(w, Sequence) and not isinstance(w, str) and len(w) == 2
            ok = ok and all(_is_real(v) and not math.isnan(v) for v in w)
            if not ok or not 0 <= w[0] < w[1]:
                raise ValueError(
                    f"comm_off window {w!r} out of range: must be (start, end) seconds with "
                    "0 <= start < end (end may be inf)"
                )
            checked.append((float(w[0]), float(w[1])))
        object.__setattr__(self, "comm_off", tuple(checked))
        spatial = self.loss == "drift" or self.interactions == "spatial"
        if not spatial:
            return
        if self.trajectories is None:
            raise ValueError(
                f"trajectories=None: loss={self.loss!r} / interactions={self.interactions!r} "
                "replay a trajectory dataset; give a built-in name or a file path"
            )
        data = self.trajectory_data
        if data.N != self.N:
            raise ValueError(f"N={self.N} out of range: the trajectories hold {data.N} robots")
        if abs(data.dt - self.dt) > 1e-9 * self.dt:
            raise ValueError(f"dt={self.dt!r} out of range: the trajectories' step is {data.dt!r}")
        if self.n_steps + 1 > data.n_samples:
            raise ValueError(
                f"T={self.T!r} out of range: the trajectories last {data.duration!r} s"
            )

    @property
    def trajectory_data(self):
        """The :class:`~sacrifice_env.trajectories.TrajectoryData` of ``trajectories``."""
        if self.trajectories is None:
            raise ValueError("this config has no trajectories")
        return _trajectory_data(self.trajectories)

    @property
    def spatial(self) -> bool:
        """True when the config replays trajectories (drift loss or spatial interactions)."""
        return self.loss == "drift" or self.interactions == "spatial"

    # --- derived quantities -------------------------------------------------------------
    @property
    def tau_L(self) -> float:
        """Time from a correction to getting lost (deterministic loss), 1/r_L, seconds."""
        return 1.0 / self.r_L

    @property
    def tau_int(self) -> float:
        """Time between swarm-wide interaction events, 1/r_int, seconds (inf if r_int=0)."""
        return math.inf if self.r_int == 0 else 1.0 / self.r_int

    @property
    def r_p(self) -> float:
        """Re-localization rate 1/tau_p, 1/s."""
        return 1.0 / self.tau_p

    @property
    def window(self) -> float:
        """The interaction-rate window actually used, seconds (tau_window or 2 tau_p)."""
        return 2.0 * self.tau_p if self.tau_window is None else float(self.tau_window)

    @property
    def n_steps(self) -> int:
        """Steps in one episode, T / dt."""
        return int(round(self.T / self.dt))

    @property
    def window_steps(self) -> int:
        """Steps in the interaction-rate window (at least one), at most the episode's: a
        longer window would count the same interactions over the same elapsed time."""
        return min(max(1, steps_for(self.window, self.dt)), self.n_steps)

    @property
    def window_rows(self) -> int:
        """Counts each robot's window keeps per step: all and effective interactions, and
        with ``observe_corrective`` a DR's meetings with a PL."""
        return 3 if self.observe_corrective else 2

    @property
    def tau_p_steps(self) -> int:
        """Steps a deterministic PL_dagger lasts: the first step end at or after tau_p."""
        return max(1, steps_for(self.tau_p, self.dt))

    @property
    def tau_L_steps(self) -> float:
        """tau_L in steps (not rounded): a DR is lost once its age in steps exceeds this."""
        return _steps_unrounded(self.tau_L, self.dt)

    @property
    def tau_L_steps_per_agent(self) -> tuple[float, ...]:
        """Each robot's tau_L in steps, as :attr:`tau_L_steps` (``r_L_factor`` divides it)."""
        return tuple(_steps_unrounded(1.0 / r, self.dt) for r in self.r_L_per_agent)

    @property
    def tau_p_steps_per_agent(self) -> tuple[int, ...]:
        """Steps each robot's deterministic PL_dagger lasts, as :attr:`tau_p_steps`."""
        return tuple(max(1, steps_for(t, self.dt)) for t in self.tau_p_per_agent)

    @property
    def dp0_per_agent(self) -> tuple[float, ...]:
        """delta p_0 of each robot, metres."""
        if isinstance(self.dp0, tuple):
            return self.dp0
        return (float(self.dp0),) * self.N

    @property
    def err_thresh(self) -> tuple[float, ...]:
        """|delta p| at which each robot's gamma equals gamma_thresh, metres."""
        factor = -math.log1p(-self.gamma_thresh)
        return tuple(d * factor for d in self.dp0_per_agent)

    @property
    def initial_pl_indices(self) -> tuple[int, ...]:
        """Indices of the robots that start as PL."""
        if isinstance(self.initial_pl, tuple):
            return self.initial_pl
        return tuple(range(self.initial_pl))

    def replace(self, **changes: Any) -> SwarmConfig:
        """A copy with some fields changed (and validated); accepts tau_L / tau_int too."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        _apply_overrides(fields, changes)
        return SwarmConfig(**fields)


# What the two spatial presets of paper section 6 share.
_SECTION_6 = dict(
    dt=0.1,
    T=200.0,
    loss="drift",
    interactions="spatial",
    collaboration="smart",
    tau_p=20.0,
    pl_dagger="deterministic",
)

PRESETS: dict[str, dict[str, Any]] = {
    # Eqs. (1)-(8) in expectation: memoryless loss and interactions, exponential PL_dagger,
    # basic collaboration, at the parameters of the paper's Fig. 4.
    "meanfield": dict(
        N=30,
        dt=0.25,
        T=1000.0,
        loss="poisson",
        r_L=0.04,
        interactions="poisson",
        r_int=1.0,
        collaboration="basic",
        tau_p=100.0,
        pl_dagger="exponential",
    ),
    # The agent-based simulations of paper section 5. dt divides tau_L = 3.46 s exactly.
    "paper_abm": dict(
        N=30,
        dt=0.02,
        T=200.0,
        loss="deterministic",
        r_L=1 / 3.46,
        interactions="periodic",
        r_int=10.0,
        collaboration="smart",
        tau_p=10.0,
        pl_dagger="deterministic",
    ),
    # Paper section 6.2: ten robots random-walking on a cylinder, replayed with random
    # rotations and shifts of their trajectories; tau_window = 2 tau_p. Collaboration is
    # smart: the paper's PLs correct every dead reckoner they see.
    "cylinder10": dict(
        _SECTION_6, N=10, dp0=1.0, trajectories="cylinder10", placement="random"
    ),
    # Paper section 6.1: one trajectory copied at 5 and 10 mm along the axis, the middle
    # robot the only one that sees both others; starts [DR, PL, DR].
    "formation3": dict(
        _SECTION_6, N=3, dp0=(1.0, 1.3, 1.5), trajectories="formation3",
        placement="identity", initial_pl=(1,),
    ),
}

DEFAULT_PRESET = "paper_abm"

_FIELDS = tuple(f.name for f in dataclasses.fields(SwarmConfig))
_ALIASES = {"tau_L": "r_L", "tau_int": "r_int"}
_DEFAULT_DT = next(f.default for f in dataclasses.fields(SwarmConfig) if f.name == "dt")


def make_config(preset: str | None = DEFAULT_PRESET, **overrides: Any) -> SwarmConfig:
    """Build a validated config from a preset and keyword overrides.

    ``preset=None`` starts from the dataclass defaults. ``tau_L`` and ``tau_int`` may be
    given instead of ``r_L`` and ``r_int`` (giving both of a pair is an error). An unknown
    keyword or preset raises ``ValueError`` listing the valid ones.
    """
    if preset is not None and (not isinstance(preset, str) or preset not in PRESETS):
        raise ValueError(f"preset={preset!r} unknown; valid presets: {sorted(PRESETS)}")
    fields: dict[str, Any] = dict(PRESETS[preset]) if preset is not None else {}
    fields["preset"] = preset
    _apply_overrides(fields, overrides)
    return SwarmConfig(**fields)


def _apply_overrides(fields: dict[str, Any], overrides: dict[str, Any]) -> None:
    names = (*_FIELDS, *_ALIASES, "max_cycles")
    unknown = sorted(set(overrides) - set(names) - {"preset"})
    if unknown:
        raise ValueError(f"unknown config field(s) {unknown}; valid fields: {sorted(names)}")
    overrides = dict(overrides)
    cycles = overrides.pop("max_cycles", None)
    if "preset" in overrides:
        raise ValueError("preset cannot be overridden: pass it as make_config(preset=...)")
    for time_name, rate_name in _ALIASES.items():
        if time_name in overrides and rate_name in overrides:
            raise ValueError(f"give {time_name} or {rate_name}, not both")
    for name, value in overrides.items():
        if name in _ALIASES:
            rate_name = _ALIASES[name]
            if not _is_real(value) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name}={value!r} out of range: must be a finite float > 0")
            fields[rate_name] = 1.0 / float(value)
        else:
            fields[name] = value
    if cycles is not None:
        # PettingZoo's name for the episode length: steps, so T = max_cycles * dt
        if "T" in overrides:
            raise ValueError("give max_cycles or T, not both")
        if not _is_int(cycles) or not 1 <= cycles <= MAX_STEPS:
            raise ValueError(f"max_cycles={cycles!r} out of range: must be an int in "
                             f"[1, {MAX_STEPS}] (steps per episode, T / dt)")
        dt = fields.get("dt", _DEFAULT_DT)
        if not _is_real(dt) or not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt={dt!r} out of range: must be a finite float > 0")
        fields["T"] = int(cycles) * float(dt)


def _trajectory_data(name_or_path: str):
    from . import trajectories  # numpy-only, but most configs never need it

    if name_or_path in trajectories.DATASETS:
        return trajectories.builtin(name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(
            f"trajectories={name_or_path!r} is neither a built-in dataset "
            f"{list(trajectories.DATASETS)} nor an existing file"
        )
    return _load_file(str(path.resolve()), path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _load_file(path: str, mtime_ns: int):
    # keyed on the modification time too, so an edited file is read again
    from . import trajectories

    return trajectories.load(path)


def steps_for(seconds: float, dt: float) -> int:
    """Whole steps covering ``seconds``: the first step end at or after it."""
    q = seconds / dt
    return int(round(q)) if _near_int(q) else math.ceil(q)


def _steps_unrounded(seconds: float, dt: float) -> float:
    """``seconds`` in steps of ``dt``, snapped to a whole number only where it is one up to
    floating-point error."""
    q = seconds / dt
    return float(round(q)) if _near_int(q) else q


def _near_int(q: float) -> bool:
    return abs(q - round(q)) <= 1e-9 * max(1.0, abs(q))


def _is_real(v: Any) -> bool:
    return isinstance(v, Real) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, Integral) and not isinstance(v, bool)


def _check_int(cfg: SwarmConfig, name: str, low: int, high: int | None = None) -> None:
    v = getattr(cfg, name)
    allowed = f"an int in [{low}, {high}]" if high is not None else f"an int >= {low}"
    if not _is_int(v) or v < low or (high is not None and v > high):
        raise ValueError(f"{name}={v!r} out of range: must be {allowed}")
    object.__setattr__(cfg, name, int(v))


def observation_fields(heterogeneous: bool = False, corrective: bool = False,
                       memory: bool = False) -> tuple[str, ...]:
    """The observation columns of a config with these options, in order (see
    :attr:`SwarmConfig.obs_fields`); every option appends, so the paper's columns always
    come first."""
    from .state import EXTRA_FIELDS, OBS_FIELDS, TYPE_FIELDS

    fields = OBS_FIELDS + (TYPE_FIELDS if heterogeneous else ())
    if corrective:
        fields += (EXTRA_FIELDS[0],)
    if memory:
        fields += (EXTRA_FIELDS[1],)
    return fields


def _check_real(
    cfg: SwarmConfig,
    name: str,
    low: float,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    v = getattr(cfg, name)
    lo = "(" if low_open else "["
    hi = ")" if high_open or high == math.inf else "]"
    allowed = f"a finite float in {lo}{low:g}, {high:g}{hi}"
    ok = _is_real(v) and math.isfinite(v)
    if ok:
        ok = (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if not ok:
        raise ValueError(f"{name}={v!r} out of range: must be {allowed}")
    object.__setattr__(cfg, name, float(v))


def _check_choice(cfg: SwarmConfig, name: str, choices: tuple[str, ...]) -> None:
    v = getattr(cfg, name)
    if v not in choices:
        raise ValueError(f"{name}={v!r} unknown; valid values: {list(choices)}")
