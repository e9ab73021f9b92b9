"""Would this machine rebuild these policies bit for bit? Each one's first iteration, rerun.

    .venv/bin/python -m train.rebuild results/policies/*.pt results/policies/*/*.pt
    ATEN_CPU_CAPABILITY=avx2 .venv/bin/python -m train.rebuild results/policies/mappo_*.pt

Training is deterministic on CPU for given arguments, torch version and CPU kernels
(:func:`train.mappo.machine`): on x86 torch dispatches its own kernels to AVX512 or AVX2,
which round some sums differently in the last digit, and the environment variable
``ATEN_CPU_CAPABILITY`` (``avx2``, ``avx512``, ``default``) picks among those the CPU has.
A rerun under other kernels starts a few ulps off and drifts within a few iterations into
another sample of the same recipe, so the first iteration decides. A policy trained on a
CPU of another kind may be rebuilt under neither setting (README, "Rebuilding the
committed policies", lists which committed ones are).

For each policy file this trains the first iteration of its run again, from the arguments
the file records, in a temporary folder and without evaluations, and compares the logged
first iteration (``<name>.log.csv`` beside ``<name>.pt``, or ``log.csv`` beside a run's
``policy.pt``) with the rerun's, digit for digit: its productivity, the update's losses
and its entropy. It runs on one thread, as ``train.sweep``'s runs do.
Prints one line per file, ``same`` or ``differs``, with the kernels of this process and
those the file records (newer files only), and exits with 1 when any differs, 2 when a
file is not a policy of ``train.mappo`` or has no log.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import logging
import sys
import tempfile
from pathlib import Path

import torch

from . import files
from .args import saved_args
from .mappo import machine, train

# the first log row's columns that a rerun must give again exactly: the others time the
# machine, come from evaluations the rerun skips, or (the loss before and after the update)
# were taken on the whole batch by logs older than 0aee30b
COMPARED = ("productivity", "steady_productivity", "loss_objective", "loss_critic",
            "loss_entropy", "entropy")


def first_row(log: Path) -> dict[str, float]:
    """The :data:`COMPARED` columns of a training log's first iteration."""
    if not log.is_file():
        raise files.FileFormatError(f"no training log {str(log)!r} beside the policy")
    with log.open(newline="") as fh:
        row = next(csv.DictReader(fh), None) or {}
    try:
        return {k: float(row[k]) for k in COMPARED}
    except (KeyError, TypeError, ValueError):
        raise files.FileFormatError(f"training log {str(log)!r} has no first iteration "
                                    f"with numbers for {', '.join(COMPARED)}") from None


def rerun_first_iteration(policy: Path, saved: dict) -> dict:
    """The first log row of the run that trained ``policy`` (``saved``, the file's contents,
    from :func:`train.files.load`), trained again here."""
    args = saved_args(saved["args"], policy)
    with tempfile.TemporaryDirectory() as out, contextlib.redirect_stdout(io.StringIO()):
        args = dataclasses.replace(args, total_iters=1, eval_every=0, eval_r_int=[],
                                   select="last", select_runs=0,
                                   tensorboard=False, resume=False, out=out)
        return train(args)[0]  # its log rows go to the discarded stdout


def check(policy: Path) -> tuple[bool, str]:
    """(whether the rerun's first iteration is the logged one, a line saying so)."""
    saved = files.load(policy, "policy")
    logged = first_row(files.log_of(policy))
    now = rerun_first_iteration(policy, saved)
    differ = [k for k in COMPARED if logged[k] != now[k]]
    recorded = saved.get("machine")
    kernels = (f"kernels {machine()['cpu_capability']}, file "
               f"{recorded['cpu_capability'] if recorded else 'unrecorded'}")
    if not differ:
        return True, f"same     {policy}  ({kernels})"
    k = differ[0]
    return False, (f"differs  {policy}  ({kernels}; {k} logged {logged[k]!r}, "
                   f"now {now[k]!r})")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m train.rebuild",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", type=Path, help="policy files (.pt)")
    args = parser.parse_args(argv)
    # one thread, as train.sweep's runs: on two the batch means round differently
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its buffer's INFO line a run
    status = 0
    for policy in args.policies:
        try:
            same, line = check(policy)
        except files.FileFormatError as err:
            print(f"python -m train.rebuild: error: {err}", file=sys.stderr)
            return 2
        print(line, flush=True)
        status = status or (0 if same else 1)
    return status


if __name__ == "__main__":
    sys.exit(main())
