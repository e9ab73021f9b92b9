"""Grids over two config fields. ``r_int`` and ``initial_pl`` vary per swarm inside one
batch (the core takes one interaction rate and one initial configuration per swarm); any
other field is looped over, one batch per value."""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch

from sacrifice_env.config import SwarmConfig
from sacrifice_env.evaluate import evaluate
from sacrifice_env.memory import check_batch
from sacrifice_env.points import run as points_run

BATCHED = ("r_int", "initial_pl")


def parse_values(field: str, text: str) -> list:
    """``a,b,c`` or ``START:STOP:COUNT[:log]`` (integers for initial_pl and N)."""
    integer = field in ("initial_pl", "N")
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] != "log"):
                raise ValueError
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1:
                raise ValueError
            values = (np.geomspace(start, stop, count) if len(parts) == 4
                      else np.linspace(start, stop, count))
            values = values.tolist()
        else:
            values = [float(v) if not integer else v for v in text.split(",")]
        if integer:
            rounded = [int(round(float(v))) for v in values]
            if any(abs(float(v) - r) > 1e-9 for v, r in zip(values, rounded)):
                raise ValueError
            values = sorted(set(rounded))
    except ValueError:
        raise ValueError(
            f"values for {field} must be 'a,b,c' or 'START:STOP:COUNT[:log]'"
            f"{' of integers' if integer else ''}, got {text!r}") from None
    return values


def run_sweep(policy, cfg: SwarmConfig, x: str, xs: list, y: str, ys: list, runs: int,
              seed: int, progress: bool = False, ray: str | None = None) -> list[dict]:
    """Evaluate ``policy`` at every (x, y) of the grid, ``runs`` swarms each; one row per
    grid point with the steady-state and whole-episode summaries. The values of a field
    the core batches (r_int, initial_pl) run as one batch; each value of another field is
    an independent point, run here one after the other or, with ``ray`` (an address, as
    :func:`sacrifice_env.points.run` takes it), as Ray tasks; the rows are the same."""
    if x == y:
        raise ValueError(f"--x and --y are both {x!r}")
    for field in (x, y):
        if field not in SwarmConfig.__dataclass_fields__ or field == "preset":
            raise ValueError(f"unknown config field {field!r}; valid fields: "
                             f"{sorted(f for f in SwarmConfig.__dataclass_fields__ if f != 'preset')}")
    looped = [f for f in (x, y) if f not in BATCHED]
    batched = [f for f in (x, y) if f in BATCHED]
    grid = {x: xs, y: ys}
    cells = [dict(zip(batched, c)) for c in itertools.product(*(grid[f] for f in batched))]
    points = []
    for outer in itertools.product(*(grid[f] for f in looped)):
        base = cfg.replace(**dict(zip(looped, outer)))
        for cell in cells:  # validate every value before anything runs
            base.replace(**cell)
        check_batch(base, len(cells) * runs)
        points.append((policy, base, dict(zip(looped, outer)), cells, (x, y), runs, seed,
                       progress and ray is None))
    outcomes = points_run(_outer_point, points, ray=ray, desc="sweep points",
                          progress=progress and ray is not None)
    failed = [o for o in outcomes if not o.ok]
    if failed:
        raise RuntimeError("; ".join(f"{o.point[2]}: {o.error}" for o in failed))
    return [row for o in outcomes for row in o.value]


def _outer_point(policy, base: SwarmConfig, outer: dict, cells: list[dict], xy: tuple,
                 runs: int, seed: int, progress: bool) -> list[dict]:
    """The rows of one value of the looped fields: every cell of the batched ones in one
    batch of ``len(cells) * runs`` swarms."""
    x, y = xy
    B = len(cells) * runs
    r_int = [c.get("r_int", base.r_int) for c in cells for _ in range(runs)]
    masks = torch.zeros((B, base.N), dtype=torch.bool)
    for i, cell in enumerate(c for c in cells for _ in range(runs)):
        if "initial_pl" in cell:
            n_pl = cell["initial_pl"]
        else:
            own = policy.initial_pl(base.replace(r_int=cell.get("r_int", base.r_int)))
            n_pl = base.initial_pl if own is None else own
        masks[i, list(range(n_pl)) if isinstance(n_pl, int) else list(n_pl)] = True
    batched_r_int = any("r_int" in c for c in cells)
    res = evaluate(policy, base, B, seed, initial_pl=masks,
                   r_int=r_int if batched_r_int else None, progress=progress)
    rows = []
    for j, cell in enumerate(cells):
        part = slice(j * runs, (j + 1) * runs)
        steady, episode = res.steady[part], res.episode[part]
        row = dict(outer)
        row.update(cell)
        row.update({
            "runs": runs,
            "steady_mean": float(steady.mean()),
            "steady_std": float(steady.std(ddof=1)) if runs > 1 else math.nan,
            "episode_mean": float(episode.mean()),
            "episode_std": float(episode.std(ddof=1)) if runs > 1 else math.nan,
        })
        rows.append({k: row[k] for k in (x, y)} | {k: v for k, v in row.items() if k not in (x, y)})
    return rows

