"""The independent points of a long job (training runs, evaluation cells), run here or as
Ray tasks.

    outcomes = run(fn, [(a, b), (c, d)], ray=None, workers=2)   # local processes
    outcomes = run(fn, points, ray="auto")                        # a running Ray cluster
    values = run_all(fn, points, what="cell", job="my job")      # or raise if any failed

Each point is the argument tuple of one call ``fn(*point)``; ``fn`` must be importable by
name (a module-level function), since it runs in other processes. ``ray`` is ``None``
(local: in this process when ``workers`` is 1, else that many spawned processes), or a
Ray address: ``"auto"`` (the cluster this machine belongs to), ``"local"`` (a new Ray on
this machine, all its CPUs), or ``"host:port"`` / ``"ray://host:10001"``. A Ray session
already started by the caller (``ray.init(...)``) is used as it is. Each point takes one
CPU. Every point runs to the end whatever the others do: a point that raises comes back as
an :class:`Outcome` with its error, for the caller to report (and to rerun: the callers'
jobs skip the points that are done).
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm


@dataclass
class Outcome:
    """One point's result, or the error it raised (then ``value`` is None)."""

    point: tuple
    value: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def run(fn: Callable, points: Sequence[tuple], ray: str | None = None, workers: int = 1,
        desc: str = "points", progress: bool = True) -> list[Outcome]:
    """``fn(*point)`` for every point, in the points' order."""
    points = [tuple(p) for p in points]
    if not points:
        return []
    if ray is not None:
        return _run_ray(fn, points, ray, desc, progress)
    if workers <= 1:
        return [_call(fn, p) for p in tqdm(points, desc=desc, disable=not progress)]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(points)), mp_context=context) as pool:
        futures = {pool.submit(_call, fn, p): i for i, p in enumerate(points)}
        outcomes: list[Outcome | None] = [None] * len(points)
        for future in tqdm(as_completed(futures), total=len(points), desc=desc,
                           disable=not progress):
            outcomes[futures[future]] = future.result()
    return outcomes


def _call(fn: Callable, point: tuple) -> Outcome:
    try:
        return Outcome(point, fn(*point))
    except Exception as err:  # reported, not raised: the other points go on
        return Outcome(point, error=_describe(err))


def _describe(err: BaseException) -> str:
    lines = traceback.format_exception_only(type(err), err)
    return "".join(lines).strip().splitlines()[-1]


def _run_ray(fn: Callable, points: list[tuple], address: str, desc: str,
             progress: bool) -> list[Outcome]:
    try:
        import ray
    except ImportError:
        raise RuntimeError("--ray needs Ray: pip install 'sacrifice_env[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address, log_to_driver=False)
    task = ray.remote(num_cpus=1, max_retries=0)(_call)
    refs = [task.remote(fn, p) for p in points]
    index = {ref: i for i, ref in enumerate(refs)}
    outcomes: list[Outcome | None] = [None] * len(points)
    pending = list(refs)
    with tqdm(total=len(points), desc=desc, disable=not progress) as bar:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                i = index[ref]
                try:
                    outcomes[i] = ray.get(ref)
                except Exception as err:  # the worker itself died
                    outcomes[i] = Outcome(points[i], error=_describe(err))
                bar.update(1)
    return outcomes


def report(outcomes: Sequence[Outcome], what: str = "point") -> int:
    """Print every failed point; the number of them (0: all done)."""
    failed = [o for o in outcomes if not o.ok]
    for o in failed:
        print(f"{what} {o.point!r} failed: {o.error}", flush=True)
    if failed:
        print(f"{len(failed)} of {len(outcomes)} {what}s failed; run the command again to "
              "redo them (the finished ones are kept)", flush=True)
    return len(failed)


def run_all(fn: Callable, points: Sequence[tuple], what: str = "point", job: str = "job",
            **options) -> list:
    """:func:`run` (``options`` are its keywords), then :func:`report`: every point's value
    in the points' order, or RuntimeError naming ``job`` once the failures are printed."""
    outcomes = run(fn, points, **options)
    if report(outcomes, what):
        raise RuntimeError(f"{job}: some {what}s failed (above)")
    return [o.value for o in outcomes]
