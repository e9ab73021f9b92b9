"""Robot trajectories on a cylinder, for the spatial model of the paper's section 6.

The paper's hardware experiment puts ten Rovables (magnetic climbing robots about 2 cm
long) on a vertical metal cylinder, records their true positions with Vicon and their own
IMU-only dead-reckoned estimates, and replays the recording offline. This module holds such
a recording (:class:`TrajectoryData`), reads and writes it (:func:`load`, :func:`save`),
makes a synthetic one (:func:`generate`), and ships one: the built-in datasets
``cylinder10`` (ten random walkers, paper section 6.2) and ``formation3`` (one walker copied
at 0, 5 and 10 mm along the axis, paper section 6.1), see :func:`builtin`.

Geometry and units
------------------
SI throughout: metres, seconds, radians. The cylinder's axis is the z axis and its base is
at z = 0; its outer surface is ``sqrt(x**2 + y**2) == radius`` for ``0 <= z <= height``.
A position is the base of a robot's sensor, ``(x, y, z)`` on that surface; its cylindrical
form is ``theta = atan2(y, x)``, ``z``. The environment's "drift" loss uses only
``offset = dead_reckoned - truth``: a dead reckoner last corrected at sample c has at sample
t the error ``|offset[t] - offset[c]|``.

File format ``sacrifice-trajectories/1``
----------------------------------------
A NumPy ``.npz`` archive (``np.savez`` or ``np.savez_compressed``; read with
``allow_pickle=False``, so no object arrays) with these keys:

=================  =========  =====================================================
key                shape      content
=================  =========  =====================================================
``format``         ()         the string ``"sacrifice-trajectories/1"``
``units``          ()         unit of the four length fields: "m", "cm" or "mm"
``time``           (T,)       sample times, s: start at 0, strictly increasing, one
                              uniform step (relative tolerance 1e-6)
``truth``          (N, T, 3)  true sensor-base positions x, y, z (Vicon); N >= 2
``dead_reckoned``  (N, T, 3)  each robot's own estimate of the same (IMU); free to
                              leave the surface
``radius``         ()         cylinder radius, > 0
``height``         ()         cylinder height, > 0
=================  =========  =====================================================

Every truth sample must lie on the surface: ``|sqrt(x**2 + y**2) - radius|`` and the
distance of z outside ``[0, height]`` at most ``0.05 * radius``. No NaN or inf anywhere.
A lab with recorded data resamples each robot's Vicon track and its dead-reckoned track
onto one common time grid (the paper's robots were recorded one after another, so the
grid is time since each robot's start) and writes the arrays, e.g.::

    np.savez_compressed("lab.npz", format="sacrifice-trajectories/1", units="mm",
                        time=t, truth=vicon_mm, dead_reckoned=imu_mm,
                        radius=150.0, height=600.0)

:func:`load` checks all of the above and raises ``ValueError`` naming the file and the
field; :func:`save` always writes metres.

The synthetic generator
-----------------------
:func:`generate` stands in for the recording until a lab supplies one.

Truth (:class:`Walk`): each robot walks on the unrolled surface (arc length
``u = radius * theta``, height z) at its own constant speed of 1.5 to 2 cm/s, stopping now
and then to inspect (exponential run and pause lengths); its heading diffuses slowly, and
now and then it makes a sharp turn at a finite turn rate. It reflects off bands 2 cm from
the rims; theta wraps. Start positions and headings are uniform over the surface.

Dead reckoning (:class:`ImuModel`): the estimate integrates the true velocity plus a
velocity error ``e_v`` in the tangent plane, which relaxes towards zero (the estimator's
filter; this keeps its statistics stationary over a run) and is driven by

- accelerometer noise, louder while climbing against gravity and during sharp turns;
- gravity leaking through an in-plane attitude error eps: the estimator removes a gravity
  vector rotated by eps and keeps ``g * (sin eps, cos eps - 1)``, a steady horizontal
  acceleration error. eps is each robot's fixed misalignment (about 1 degree, either sign)
  plus a mean-reverting random walk (gyro bias) that also jumps by the gyro's scale-factor
  error times every angle turned;
- slip kicks, sudden velocity errors at random times, more frequent while climbing.

While a robot stands still, zero-velocity updates pull ``e_v`` to zero within a fraction of
a second. Every estimator starts at t = 0 with no velocity error (the robots were at rest
when it was started). The error is accumulated in 3-D along the local tangent directions,
as an IMU-only estimator that knows nothing of the cylinder would, so ``dead_reckoned``
leaves the surface and ``offset[t] - offset[c]`` is exactly the error a dead reckoner reset
to the truth at c has at t. (Wrapping the estimate back onto the surface instead would cap
the horizontal error at the diameter, 0.3 m, below the 0.51 m at which a robot is lost.)

Calibration
-----------
The defaults were fitted to the paper's two interaction-free numbers for ten robots over
T = 200 s with tau_p = 20 s, delta p_0 = 1 m and gamma_thresh = 0.4 (a robot is lost past
``-ln(0.6) m = 0.511 m`` of error): fixed modes 0.02 and individual mode-switching 0.138,
both computed by :func:`loss_statistics`, and to nothing else. The overall level of the
error amplitudes (searched as ``ImuModel.error_scale``, then folded into the defaults so
that ``error_scale=1``) sets both; ``ImuModel.velocity_time`` sets their ratio (a fresh
estimator loses its way more slowly than one corrected in mid-run, which keeps its velocity
error). With the defaults, ``generate(seed=s)`` gives
(``python -m sacrifice_env.trajectories --seed s --out FILE`` prints these):

=========  =============  ====================  ==================  ================
seed       fixed modes    individual switching  mean time to lost   never lost
=========  =============  ====================  ==================  ================
paper      0.02           0.138
0 shipped  0.0207         0.1287                3.02 s              416 of 20000
1          0.0177         0.1239                2.66 s              204
2          0.0220         0.1285                2.98 s              267
3          0.0155         0.1417                2.98 s              196
4          0.0249         0.1361                2.74 s              208
0-39       0.0192 +- 13%  0.132 +- 8%           2.84 s
=========  =============  ====================  ==================  ================

(time to lost from a correction at every sample but the last; "never lost" counts the
corrections whose robot stays found to the end, left out of the mean.) The fixed-mode
number rests on one first passage per robot, so with ten robots it varies by about 13 %
(one standard deviation) from seed to seed, individual switching by 8 %. The shipped
``cylinder10`` is seed 0; remake it with ``python -m sacrifice_env.trajectories``.
"""

from __future__ import annotations

import argparse
import functools
import io
import math
import pickle
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from numbers import Integral, Real
from pathlib import Path

import numpy as np

from .outputs import unwritable, write_atomic

FORMAT = "sacrifice-trajectories/1"
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
KEYS = ("format", "units", "time", "truth", "dead_reckoned", "radius", "height")
DATASETS = ("cylinder10", "formation3")
# The robot of cylinder10 whose trajectory formation3 copies. The paper copies its robot 0;
# ours is the one whose formation gives individual switching nearest the paper's 0.22
# (robots 0-9: 0.144, 0.154, 0.130, 0.160, 0.210, 0.140, 0.160, 0.166, 0.168, 0.219), a
# calibration on that interaction-free number like the error scale's, made before any
# collaborative result of it was looked at.
FORMATION_ROBOT = 9
G = 9.81
"""Gravity, m/s^2."""

# how far off the surface (and past the rims) a true position may be, as a fraction of the
# radius: marker placement and Vicon noise, not a robot off the structure
SURFACE_TOLERANCE = 0.05
# relative spread allowed in the time step
DT_TOLERANCE = 1e-6
_SHIPPED = "cylinder10.npz"


@dataclass(frozen=True, eq=False)
class TrajectoryData:
    """True and dead-reckoned positions of N robots on a cylinder, sampled at T times.

    Built from any array-likes; it keeps float64 read-only copies, and checks them as
    :func:`load` does (``ValueError`` naming the field)."""

    time: np.ndarray
    """(T,) sample times, s: 0, dt, 2 dt, ..."""
    truth: np.ndarray
    """(N, T, 3) true sensor-base positions x, y, z, m, on the surface."""
    dead_reckoned: np.ndarray
    """(N, T, 3) each robot's dead-reckoned estimate of its position, m."""
    radius: float
    """Cylinder radius, m."""
    height: float
    """Cylinder height, m (the base is at z = 0)."""

    def __post_init__(self) -> None:
        for name in ("time", "truth", "dead_reckoned"):
            array = _float_array(getattr(self, name), name)
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        for name in ("radius", "height"):
            object.__setattr__(self, name, _positive_scalar(getattr(self, name), name))
        _check_time(self.time)
        _check_positions(self)

    @property
    def N(self) -> int:
        """Number of robots."""
        return self.truth.shape[0]

    @property
    def n_samples(self) -> int:
        """Number of samples T (the times 0 .. duration)."""
        return self.time.shape[0]

    @property
    def dt(self) -> float:
        """Sample step, s."""
        return float(self.time[-1] / (self.n_samples - 1))

    @property
    def duration(self) -> float:
        """Time of the last sample, s."""
        return float(self.time[-1])

    @property
    def offset(self) -> np.ndarray:
        """(N, T, 3) dead-reckoning error vectors, ``dead_reckoned - truth``, m."""
        return self.dead_reckoned - self.truth

    def cylindrical(self) -> tuple[np.ndarray, np.ndarray]:
        """The true positions as (theta (N, T) in (-pi, pi], z (N, T) in metres)."""
        return np.arctan2(self.truth[..., 1], self.truth[..., 0]), self.truth[..., 2].copy()


def _float_array(value, name: str) -> np.ndarray:
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not a numeric array ({e})") from None
    if raw.dtype.kind == "c":  # numpy would drop the imaginary part with a mere warning
        raise ValueError(f"{name}: complex values; positions and times must be real")
    try:
        array = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not a numeric array ({e})") from None
    if not np.isfinite(array).all():
        raise ValueError(f"{name}: holds NaN or inf")
    return array


def _positive_scalar(value, name: str) -> float:
    array = _float_array(value, name)
    if array.ndim != 0:
        raise ValueError(f"{name}: must be a scalar, got shape {array.shape}")
    if not array > 0:
        raise ValueError(f"{name}={float(array)!r}: must be > 0")
    return float(array)


def _check_time(time: np.ndarray) -> None:
    if time.ndim != 1:
        raise ValueError(f"time: must be 1-D, got shape {time.shape}")
    if time.shape[0] < 2:
        raise ValueError(f"time: needs at least 2 samples, got {time.shape[0]}")
    step = np.diff(time)
    if not (step > 0).all():
        k = int(np.argmin(step > 0))
        raise ValueError(f"time: not strictly increasing (time[{k + 1}] <= time[{k}])")
    dt = float(time[-1] - time[0]) / (time.shape[0] - 1)
    if abs(time[0]) > DT_TOLERANCE * dt:
        raise ValueError(f"time: must start at 0, starts at {float(time[0])!r} s")
    worst = float(np.abs(step - dt).max())
    if worst > DT_TOLERANCE * dt:
        raise ValueError(
            f"time: step not uniform (steps differ from the mean {dt:.9g} s by up to "
            f"{worst:.3g} s; the tolerance is {DT_TOLERANCE} relative)"
        )


def _check_positions(data: TrajectoryData) -> None:
    T = data.time.shape[0]
    if data.truth.ndim != 3 or data.truth.shape[1:] != (T, 3):
        raise ValueError(
            f"truth: shape {data.truth.shape}, expected (N, {T}, 3) for the {T} times"
        )
    if data.dead_reckoned.shape != data.truth.shape:
        raise ValueError(
            f"dead_reckoned: shape {data.dead_reckoned.shape}, expected that of truth "
            f"{data.truth.shape}"
        )
    if data.truth.shape[0] < 2:
        raise ValueError(f"truth: holds {data.truth.shape[0]} robot(s), needs N >= 2")
    tol = SURFACE_TOLERANCE * data.radius
    r = np.hypot(data.truth[..., 0], data.truth[..., 1])
    off = np.abs(r - data.radius)
    if off.max() > tol:
        i, t = np.unravel_index(np.argmax(off), off.shape)
        raise ValueError(
            f"truth: robot {i} at sample {t} is {r[i, t]:.6g} m from the axis, off the "
            f"surface of radius {data.radius!r} m (tolerance {tol:.3g} m)"
        )
    z = data.truth[..., 2]
    outside = np.maximum(-z, z - data.height)
    if outside.max() > tol:
        i, t = np.unravel_index(np.argmax(outside), outside.shape)
        raise ValueError(
            f"truth: robot {i} at sample {t} has z={z[i, t]:.6g} m, outside [0, "
            f"{data.height!r}] m (tolerance {tol:.3g} m)"
        )


# --- the file ----------------------------------------------------------------------------
def save(data: TrajectoryData, path: str | Path) -> None:
    """Write ``data`` to ``path`` in the ``sacrifice-trajectories/1`` format, in metres,
    atomically (an interrupted write leaves any previous file whole)."""
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        format=np.array(FORMAT),
        units=np.array("m"),
        time=data.time,
        truth=data.truth,
        dead_reckoned=data.dead_reckoned,
        radius=np.array(data.radius),
        height=np.array(data.height),
    )
    write_atomic(path, buf.getvalue())


def load(path: str | Path) -> TrajectoryData:
    """Read and check a ``sacrifice-trajectories/1`` file (see the module docstring).

    Lengths come back in metres. A file that breaks the format raises ``ValueError`` whose
    message names the file and the field; a missing file raises ``FileNotFoundError``."""
    path = Path(path)
    try:
        archive = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError) as e:
        raise ValueError(f"{path}: not a .npz archive ({e})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        # a bad file is bad input, whatever its type
        raise ValueError(f"{path}: a single .npy array, not a .npz archive with keys {KEYS}")  # noqa: TRY004
    with archive:
        fields = {}
        for key in KEYS:
            if key not in archive.files:
                raise ValueError(f"{path}: missing key {key!r} (a {FORMAT} file has {KEYS})")
            try:
                fields[key] = archive[key]
            except (ValueError, OSError, zipfile.BadZipFile) as e:
                raise ValueError(f"{path}: {key}: unreadable ({e})") from None
    try:
        fmt = _string(fields.pop("format"), "format")
        if fmt != FORMAT:
            raise ValueError(f"format={fmt!r}: unknown, this reader knows {FORMAT!r}")
        units = _string(fields.pop("units"), "units")
        if units not in UNITS:
            raise ValueError(f"units={units!r}: unknown, must be one of {sorted(UNITS)}")
        scale = UNITS[units]
        for key in ("truth", "dead_reckoned", "radius", "height"):
            fields[key] = _float_array(fields[key], key) * scale
        return TrajectoryData(**fields)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def _string(array: np.ndarray, name: str) -> str:
    if array.ndim != 0 or array.dtype.kind not in "US":
        raise ValueError(f"{name}: must be a string, got {array.dtype} array of shape {array.shape}")
    value = array[()]
    return value.decode() if isinstance(value, bytes) else str(value)


@functools.cache
def builtin(name: str) -> TrajectoryData:
    """A shipped dataset: ``"cylinder10"`` (ten random walkers, :func:`generate` with seed
    0) or ``"formation3"`` (its robot ``FORMATION_ROBOT`` in a three-robot formation,
    :func:`formation`).
    Cached; the arrays are read-only."""
    if name == "cylinder10":
        with resources.as_file(resources.files(__package__) / "data" / _SHIPPED) as path:
            return load(path)
    if name == "formation3":
        return formation(builtin("cylinder10"), robot=FORMATION_ROBOT)
    raise ValueError(f"trajectories={name!r}: unknown built-in dataset; valid names: {list(DATASETS)}")


def formation(
    data: TrajectoryData, robot: int = 0, shifts: Sequence[float] = (0.0, 0.005, 0.010)
) -> TrajectoryData:
    """Copies of one robot's trajectory shifted along the axis by ``shifts`` (metres), all
    with that robot's dead-reckoning error, as the paper's section 6.1 fakes a formation."""
    if not 0 <= robot < data.N:
        raise ValueError(f"robot={robot!r} out of range: the data hold robots 0..{data.N - 1}")
    dz = np.zeros((len(shifts), 1, 3))
    dz[:, 0, 2] = _float_array(shifts, "shifts")
    return TrajectoryData(
        time=data.time,
        truth=data.truth[robot] + dz,
        dead_reckoned=data.dead_reckoned[robot] + dz,
        radius=data.radius,
        height=data.height,
    )


# --- the generator -----------------------------------------------------------------------
@dataclass(frozen=True)
class Walk:
    """How the synthetic robots move. Lengths in metres, times in seconds, angles in
    radians."""

    speed: tuple[float, float] = (0.015, 0.020)
    """Range of the robots' speeds while moving, m/s (one uniform draw per robot)."""
    run_time: float = 20.0
    """Mean time between stops while moving, s (exponential)."""
    pause_time: float = 1.0
    """Mean length of an inspection stop, s (exponential)."""
    heading_diffusion: float = 0.15
    """Heading noise while moving, rad/sqrt(s)."""
    turn_interval: float = 12.0
    """Mean time between sharp turns while moving, s (exponential)."""
    turn_angle: tuple[float, float] = (math.pi / 4, 3 * math.pi / 4)
    """Range of a sharp turn's size, rad (uniform, either direction)."""
    turn_rate: float = 1.0
    """Rate at which a sharp turn is carried out, rad/s."""
    margin: float = 0.02
    """Distance from either rim at which robots reflect, m."""

    def __post_init__(self) -> None:
        for name in ("run_time", "pause_time", "turn_interval", "turn_rate"):
            _check_nonneg(self, name, strict=True)
        _check_nonneg(self, "heading_diffusion")
        _check_nonneg(self, "margin")
        for name in ("speed", "turn_angle"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(f"{name}={getattr(self, name)!r}: must be (low, high) with 0 < low <= high")


@dataclass(frozen=True)
class ImuModel:
    """The dead-reckoning error of the synthetic robots (see the module docstring). The
    defaults are calibrated to the paper; ``error_scale`` multiplies every amplitude below,
    so the velocity error scales with it."""

    error_scale: float = 1.0
    """Overall multiplier of the error amplitudes (accelerometer noise, misalignment,
    attitude walk, scale factor, slip kicks)."""
    velocity_time: float = 1.5
    """Relaxation time of the velocity error while moving, s (the estimator's filter)."""
    zupt_time: float = 0.2
    """Relaxation time of the velocity error while standing still, s (zero-velocity
    updates)."""
    accel_noise: float = 0.05
    """Accelerometer noise driving the velocity error, m/s^2/sqrt(Hz) per axis."""
    climb_gain: float = 3.0
    """Extra accelerometer noise while climbing, as a fraction per unit of the upward part
    of the heading (straight up: 1 + climb_gain times the level)."""
    turn_gain: float = 3.0
    """Factor on the accelerometer noise during a sharp turn."""
    misalignment: tuple[float, float] = (0.012, 0.020)
    """Range of the size of each robot's fixed attitude misalignment, rad (uniform, random
    sign): the attitude error wanders about it."""
    attitude_noise: float = 0.001
    """Random walk of the attitude error eps, rad/sqrt(s)."""
    attitude_time: float = 20.0
    """Relaxation time of the attitude error, s."""
    scale_factor: float = 0.003
    """Standard deviation of each robot's gyro scale-factor error (eps gains this times
    every angle turned)."""
    slip_rate: float = 0.03
    """Rate of slip kicks while moving, 1/s."""
    slip_climb_gain: float = 4.0
    """Extra slip rate while climbing, per unit of the upward part of the heading."""
    slip_kick: float = 0.05
    """Standard deviation of a slip kick's velocity error, m/s per axis."""

    def __post_init__(self) -> None:
        for name in ("velocity_time", "zupt_time", "attitude_time"):
            _check_nonneg(self, name, strict=True)
        for name in ("error_scale", "accel_noise", "climb_gain", "attitude_noise",
                     "scale_factor", "slip_rate", "slip_climb_gain", "slip_kick"):
            _check_nonneg(self, name)
        if not (math.isfinite(self.turn_gain) and self.turn_gain >= 1):
            raise ValueError(f"turn_gain={self.turn_gain!r}: must be >= 1")
        low, high = self.misalignment
        if not 0 <= low <= high < math.pi / 2:
            raise ValueError(
                f"misalignment={self.misalignment!r}: must be (low, high) with "
                "0 <= low <= high < pi/2"
            )


def _check_nonneg(obj, name: str, strict: bool = False) -> None:
    value = getattr(obj, name)
    ok = isinstance(value, Real) and math.isfinite(value) and (value > 0 if strict else value >= 0)
    if not ok:
        raise ValueError(f"{name}={value!r}: must be a finite number {'>' if strict else '>='} 0")


def generate(
    n_robots: int = 10,
    duration: float = 200.0,
    dt: float = 0.1,
    seed: int = 0,
    radius: float = 0.15,
    height: float = 0.6,
    walk: Walk | None = None,
    imu: ImuModel | None = None,
) -> TrajectoryData:
    """Synthetic random walkers on a cylinder with IMU-only dead reckoning (see the module
    docstring), seeded by ``np.random.default_rng(seed)``. ``walk`` and ``imu`` default to
    :class:`Walk` and :class:`ImuModel`; their defaults are calibrated for dt = 0.1 s."""
    walk = Walk() if walk is None else walk
    imu = ImuModel() if imu is None else imu
    if not (isinstance(n_robots, Integral) and not isinstance(n_robots, bool) and n_robots >= 2):
        raise ValueError(f"n_robots={n_robots!r}: must be an integer >= 2")
    for name, value in (("duration", duration), ("dt", dt), ("radius", radius), ("height", height)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}={value!r}: must be a finite number > 0")
    steps = round(duration / dt)
    if steps < 1 or abs(steps * dt - duration) > 1e-9 * duration:
        raise ValueError(f"duration={duration!r}: must be a whole number of steps dt={dt!r}")
    if height <= 2 * walk.margin:
        raise ValueError(f"height={height!r}: must exceed twice the walk's margin {walk.margin!r}")
    rng = np.random.default_rng(seed)
    u, z, de = _simulate(rng, int(n_robots), steps, dt, radius, height, walk, imu)
    theta = u / radius
    truth = np.stack([radius * np.cos(theta), radius * np.sin(theta), z], axis=-1)
    # the error vector of each step along that step's tangent directions, summed from t = 0
    e_theta = np.stack([-np.sin(theta), np.cos(theta), np.zeros_like(theta)], axis=-1)
    e_z = np.array([0.0, 0.0, 1.0])
    step_error = de[..., :1] * e_theta + de[..., 1:] * e_z
    offset = np.cumsum(step_error, axis=1) - step_error[:, :1]
    return TrajectoryData(
        time=np.arange(steps + 1) * dt,
        truth=_on_grid(truth),
        dead_reckoned=_on_grid(truth + offset),
        radius=radius,
        height=height,
    )


def _on_grid(x: np.ndarray) -> np.ndarray:
    # a binary grid of about 1 micrometre, far below any motion capture's resolution: the
    # trailing zero bits halve the compressed file, and the values stay exact through it
    return np.round(x * 2.0**20) / 2.0**20


def _simulate(rng, N, steps, dt, radius, height, walk: Walk, imu: ImuModel):
    """(N, steps + 1) arc length u and height z of the truth, and (N, steps + 1, 2) the
    dead-reckoning error added over the step ending at each sample (zero at sample 0)."""
    k = imu.error_scale
    speed = rng.uniform(*walk.speed, size=N)
    u = np.empty((N, steps + 1))
    z = np.empty((N, steps + 1))
    de = np.zeros((N, steps + 1, 2))
    u[:, 0] = rng.uniform(0, 2 * math.pi * radius, size=N)
    z[:, 0] = rng.uniform(walk.margin, height - walk.margin, size=N)
    heading = rng.uniform(-math.pi, math.pi, size=N)
    # the estimators start with the robots at rest (no velocity error, the attitude error
    # in its steady state); the robots set off at t = 0
    moving = np.ones(N, dtype=bool)
    pause = np.zeros(N)
    turn = np.zeros(N)  # angle of the sharp turn still to do, signed
    tilt = k * rng.uniform(*imu.misalignment, size=N) * rng.choice([-1.0, 1.0], size=N)
    eps = rng.normal(0, k * imu.attitude_noise * math.sqrt(imu.attitude_time / 2), size=N)
    scale_factor = rng.normal(0, k * imu.scale_factor, size=N)
    ev = np.zeros((N, 2))

    p_stop = -math.expm1(-dt / walk.run_time)
    p_turn = -math.expm1(-dt / walk.turn_interval)
    a_eps = math.exp(-dt / imu.attitude_time)
    s_eps = k * imu.attitude_noise * math.sqrt(imu.attitude_time * (1 - a_eps**2) / 2)
    a_v = math.exp(-dt / imu.velocity_time)
    s_v = k * imu.accel_noise * math.sqrt(imu.velocity_time * (1 - a_v**2) / 2)
    a_zupt = math.exp(-dt / imu.zupt_time)
    low, high = walk.margin, height - walk.margin
    # every draw of a step, taken at once, whatever the robots do, so the stream of
    # random numbers does not depend on the trajectory
    draws = rng.random((steps, 6, N))
    normals = rng.standard_normal((steps, 6, N))

    for s in range(steps):
        r, n = draws[s], normals[s]
        # stop-and-go
        resume = ~moving & (pause <= dt / 2)
        stop = moving & (r[0] < p_stop)
        pause = np.where(stop, -walk.pause_time * np.log1p(-r[1]), pause - dt)
        moving = (moving & ~stop) | resume
        turn = np.where(stop, 0.0, turn)
        # heading: slow diffusion plus sharp turns at a finite rate
        start = moving & (turn == 0) & (r[2] < p_turn)
        size = walk.turn_angle[0] + (walk.turn_angle[1] - walk.turn_angle[0]) * r[3]
        turn = np.where(start, np.where(r[4] < 0.5, -size, size), turn)
        turning = moving & (turn != 0)
        done = np.clip(turn, -walk.turn_rate * dt, walk.turn_rate * dt)
        turn = turn - done
        dpsi = np.where(moving, done + walk.heading_diffusion * math.sqrt(dt) * n[0], 0.0)
        heading = heading + dpsi
        v = np.where(moving, speed, 0.0)
        vu, vz = v * np.cos(heading), v * np.sin(heading)
        u[:, s + 1] = u[:, s] + vu * dt
        zn = z[:, s] + vz * dt
        # reflect off the rim bands: mirror the position and the vertical heading
        over = zn > high
        under = zn < low
        zn = np.where(over, 2 * high - zn, np.where(under, 2 * low - zn, zn))
        heading = np.where(over | under, -heading, heading)
        z[:, s + 1] = zn

        # the dead reckoner's attitude error: gyro bias walk plus scale factor on turns
        eps = a_eps * eps + s_eps * n[1] + scale_factor * dpsi
        climb = np.where(moving, np.clip(vz / speed, 0.0, 1.0), 0.0)
        noise = s_v * (1 + imu.climb_gain * climb) * np.where(turning, imu.turn_gain, 1.0)
        leak = G * np.stack([np.sin(tilt + eps), np.cos(tilt + eps) - 1.0], axis=-1)
        p_slip = -np.expm1(-imu.slip_rate * (1 + imu.slip_climb_gain * climb) * dt)
        slip = moving & (r[5] < p_slip)
        kick = np.where(slip[:, None], k * imu.slip_kick * n[4:6].T, 0.0)
        driven = (a_v * ev + (1 - a_v) * imu.velocity_time * leak
                  + noise[:, None] * n[2:4].T + kick)
        ev = np.where(moving[:, None], driven, a_zupt * ev)
        de[:, s + 1] = ev * dt
    return u, z, de


# --- the paper's interaction-free productivities -----------------------------------------
@dataclass(frozen=True)
class LossStatistics:
    """How fast a dataset's dead reckoners get lost, and the two productivities that do not
    depend on interactions (see :func:`loss_statistics`)."""

    err_thresh: float
    """Error at which a dead reckoner is lost, m: ``-ln(1 - gamma_thresh) * dp0``."""
    mean_time_to_lost: float
    """Mean time from a correction to the first lost sample, s, over corrections at every
    sample of every robot that get lost before the end."""
    n_corrections: int
    """Corrections that count in ``mean_time_to_lost``."""
    n_never_lost: int
    """Corrections left out because their robot stays found to the end."""
    fixed: float
    """Productivity per agent of all dead reckoners, never corrected (fixed modes)."""
    individual: float
    """Productivity per agent of individual mode-switching with the penalty ``tau_p``."""

    def __str__(self) -> str:
        return (
            f"err_thresh {self.err_thresh:.4f} m | mean time to lost "
            f"{self.mean_time_to_lost:.3f} s ({self.n_corrections} corrections, "
            f"{self.n_never_lost} never lost) | fixed {self.fixed:.4f} | "
            f"individual {self.individual:.4f}"
        )


def loss_statistics(
    data: TrajectoryData, dp0: float = 1.0, gamma_thresh: float = 0.4, tau_p: float = 20.0
) -> LossStatistics:
    """Replay the dataset's dead-reckoning error as the environment's drift loss does (a
    robot corrected at sample c has error ``|offset[t] - offset[c]|`` at sample t, and is
    lost when it exceeds ``-ln(1 - gamma_thresh) * dp0``) without any interactions.

    - fixed modes: every robot dead reckons from sample 0 on; its productivity is the
      fraction of samples 1..T-1 at which it is not lost;
    - individual mode-switching: a robot works from its reference sample until its first
      lost sample, then is unproductive for ``ceil(tau_p / dt) + 1`` samples (tau_p in
      PL_dagger plus the step of switching), then works again from a new reference at the
      next sample, with zero error; the productive samples among 1..T-1 over T-1.

    Both are averaged over robots; with dead reckoners lost a mean time tau after a
    correction, individual switching comes to about ``tau / (tau + tau_p + dt)``. (A robot
    that switches from PL back to DR in the environment may count its dead reckoning from
    the sample before its restart, where it was a PL; that loses it one step sooner than
    here and lowers individual switching by a few per cent.)"""
    if not (dp0 > 0 and 0 < gamma_thresh < 1 and tau_p >= 0):
        raise ValueError(
            f"dp0={dp0!r}, gamma_thresh={gamma_thresh!r}, tau_p={tau_p!r}: need dp0 > 0, "
            "0 < gamma_thresh < 1, tau_p >= 0"
        )
    thresh = -math.log1p(-gamma_thresh) * dp0
    T = data.n_samples
    penalty = math.ceil(tau_p / data.dt - 1e-9) + 1
    taus, never, fixed, individual = [], 0, [], []
    for o in data.offset:
        first, hit = _first_lost(o, thresh)
        taus.append((first[hit] - np.flatnonzero(hit)) * data.dt)
        never += int((~hit).sum())
        fixed.append(float(np.mean(np.linalg.norm(o[1:] - o[0], axis=-1) <= thresh)))
        productive, ref = 0, 0
        while ref < T:
            end = int(first[ref]) if ref < T - 1 and hit[ref] else T
            productive += end - max(ref, 1)  # samples ref..end-1 among 1..T-1
            ref = end + penalty
        individual.append(productive / (T - 1))
    taus = np.concatenate(taus)
    return LossStatistics(
        err_thresh=thresh,
        mean_time_to_lost=float(taus.mean()) if taus.size else math.inf,
        n_corrections=int(taus.size),
        n_never_lost=never,
        fixed=float(np.mean(fixed)),
        individual=float(np.mean(individual)),
    )


def _first_lost(o: np.ndarray, thresh: float, block: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """For one robot's (T, 3) offsets and a correction at each sample c < T - 1: the first
    later sample whose error ``|o[t] - o[c]|`` exceeds ``thresh``, and whether there is one."""
    T = o.shape[0]
    sq = np.einsum("ij,ij->i", o, o)
    first = np.zeros(T - 1, dtype=np.int64)
    hit = np.zeros(T - 1, dtype=bool)
    t = np.arange(T)
    for c0 in range(0, T - 1, block):
        c = np.arange(c0, min(c0 + block, T - 1))
        # |o_t - o_c|^2 through dot products: a tenth of the work of the differences, and
        # the cancellation costs ~1e-16 |o|^2, 1e-13 m^2 for offsets of 20 m
        d2 = sq[c, None] + sq[None, :] - 2.0 * (o[c] @ o.T)
        lost = (d2 > thresh * thresh) & (t[None, :] > c[:, None])
        hit[c] = lost.any(axis=1)
        first[c] = lost.argmax(axis=1)
    return first, hit


def shipped_path() -> Path:
    """Where the ``cylinder10`` dataset lives in the source tree."""
    return Path(__file__).parent / "data" / _SHIPPED


def main(argv: Sequence[str] | None = None,
         prog: str = "python -m sacrifice_env.trajectories") -> None:
    """Generate a dataset, save it, and print its loss statistics; ``prog`` is the command
    that usage and error messages name."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Generate synthetic cylinder trajectories (the shipped cylinder10 is the "
        "default) and print how fast their dead reckoners get lost.",
    )
    parser.add_argument("--out", type=Path, default=shipped_path(),
                        help="file to write (default: the shipped %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--duration", type=float, default=200.0, help="seconds")
    parser.add_argument("--dt", type=float, default=0.1, help="sample step, seconds")
    args = parser.parse_args(argv)
    problem = unwritable(args.out)
    if problem:
        parser.error(f"--out: {problem}")
    try:
        data = generate(n_robots=args.robots, duration=args.duration, dt=args.dt, seed=args.seed)
    except ValueError as e:
        parser.error(str(e))
    save(data, args.out)
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes): {data.N} robots, "
          f"{data.n_samples} samples of {data.dt} s")
    print(loss_statistics(data))


if __name__ == "__main__":
    main()
