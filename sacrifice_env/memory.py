"""How much memory a batch of swarms takes, estimated before it is allocated.

The interaction windows dominate: a ring of ``window_steps`` per-step counts (all,
effective, and with ``observe_corrective`` a DR's meetings with a PL) for every robot of
every swarm. A config whose single swarm would need more than :data:`MAX_SWARM_BYTES` is
refused when it is built; a batch that would not fit in the memory available is refused
when a simulator starts it. Both messages give the
estimate and the fields to change.
"""

from __future__ import annotations

import os

MAX_SWARM_BYTES = 2 * 2**30  # one swarm of one config, whatever the machine
MEMORY_FRACTION = 0.7  # of the memory available now, for one batch


class TooLarge(ValueError, MemoryError):
    """A config or batch too large to allocate: a ValueError for callers that check
    configs, a MemoryError for those that guard allocations."""


def batch_bytes(cfg, B: int) -> int:
    """A generous estimate of one batch's memory: the interaction windows (``window_rows``
    counts of at most two bytes per robot and step of the window) and about 200 bytes per
    robot for the state, the observations and one step's temporaries."""
    window = B * cfg.window_steps * cfg.window_rows * cfg.N * 2
    per_robot = B * cfg.N * 200
    return window + per_robot


def available_bytes() -> int:
    """Memory available now (Linux MemAvailable), else the machine's physical memory."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _what(cfg) -> str:
    return f"window of {cfg.window_steps} steps x {cfg.N} robots"


def check_config(cfg) -> None:
    """Refuse a config whose one swarm would need more than MAX_SWARM_BYTES."""
    need = batch_bytes(cfg, 1)
    if need > MAX_SWARM_BYTES:
        raise TooLarge(
            f"N={cfg.N} with a window of {cfg.window:g} s at dt={cfg.dt:g} needs about "
            f"{need / 2**30:.1f} GiB for one swarm ({_what(cfg)}), more than the "
            f"{MAX_SWARM_BYTES / 2**30:g} GiB allowed: lower N, tau_window (or tau_p, "
            f"whose double is the default window) or T, or raise dt")


def check_batch(cfg, B: int) -> None:
    """Refuse a batch of B swarms that would take more than MEMORY_FRACTION of the memory
    available."""
    need, have = batch_bytes(cfg, B), available_bytes()
    if need > MEMORY_FRACTION * have:
        raise TooLarge(
            f"a batch of {B} swarms needs about {need / 2**30:.1f} GiB ({_what(cfg)}), "
            f"more than {MEMORY_FRACTION:.0%} of the {have / 2**30:.1f} GiB available: use "
            f"fewer swarms (runs), fewer robots or a shorter window, or a coarser dt")
