"""Whether each committed result is as new as the policies it reads, and as the code that
turns a policy file into actions.

Retraining some policies and rebuilding only the steps one has in mind leaves the other steps
that read those policies describing actors that are gone: the dilemma step kept MAPPO's
earlier r_int = 0.3 runs for a session that way. Changing how a policy acts does the same to
every step that reads one: ``pool.csv`` kept the generalist's old decision grid on paper_abm
after ``train/policy.py`` moved it. :func:`reads` says which policy files each result's step
reads, with the steps' own lookups; :func:`stale` asks git which of them, or of
:data:`READER_CODE`, were committed after the result last was. Only committed files count:
retrain or change, commit, rebuild, commit the results, then ``python -m experiments.fresh``
lists what is left to rebuild (and exits 1 if anything is).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# The modules through which every step acts with a policy file: the actor's network, its
# reading as a policy (decision grid, recut, sampling) and the grid itself. A commit to any
# of them makes every result that reads a policy stale. The training code is left out (it
# changes policies only through new policy files, which count themselves), and so is the
# loading of train.files, which refuses files but does not change what an actor does.
READER_CODE = ("train/policy.py", "train/networks.py", "baselines/grid.py")


def reads(policies: Path) -> dict[str, list[Path]]:
    """{results CSV name: the policy files in ``policies`` that its step reads}, for every
    step of ``sacrifice reproduce`` that reads learned policies."""
    from sacrifice_env.tasks import TASKS
    from train.sweep import DILEMMA, R_INT

    from . import benchmark, dilemma, hardware, heldup, lockstep, observations, pool
    from .learned import ALGOS, GENERALIST_GLOB, PRESETS, policy_groups

    policies = Path(policies)

    def groups(points) -> list[Path]:
        return [f for preset, r_int in points for _, files in policy_groups(preset, r_int, policies)
                for f in files]

    generalist = sorted(policies.glob(GENERALIST_GLOB))
    task_files = [f for name in TASKS for f in benchmark.task_policies(policies, name)]
    found = {f"learned_{preset}.csv": groups((preset, r) for r in R_INT[preset])
             for preset in PRESETS}
    found.update({
        "heldup.csv": groups(heldup.sweep_points()),
        "pool.csv": groups(pool.pool_points()),
        "dilemma.csv": [f for r_int in DILEMMA[dilemma.PRESET] for algo in ALGOS
                        for reward in dilemma.REWARDS
                        for f in dilemma.policy_files(policies, algo, r_int, reward)],
        "lockstep.csv": [f for r_int in lockstep.lockstep_points() for algo in ALGOS
                         for f in lockstep.policy_files(policies, algo, r_int)],
        "mix.csv": generalist,
        "observations.csv": generalist + sorted(policies.glob(observations.GENERALIST_OBS_GLOB))
        + sorted(policies.glob(observations.GENERALIST_GOSSIP_GLOB)),
        "benchmark.csv": generalist + task_files,
        "benchmark_who_sacrifices.csv": generalist + task_files,
        "hardware.csv": hardware.policy_files(policies),
    })
    return {name: sorted(set(files)) for name, files in found.items()}


def _git(root: Path, *args: str) -> str:
    done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"git {' '.join(args)} failed: {done.stderr.strip()}")
    return done.stdout


def stale(root: Path = ROOT, results: str = "results",
          rev: str = "HEAD") -> list[tuple[str, list[str]]]:
    """[(results CSV, the policy files it reads and the files of :data:`READER_CODE` that
    were committed after it)] for every result of :func:`reads` that git holds at ``rev`` of
    ``root``'s history; empty when every result is at least as new as what it reads. A
    result git does not hold, or one that reads no policy, is left out."""
    root = Path(root).resolve()
    out = []
    for name, files in reads(root / results / "policies").items():
        csv = f"{results}/{name}"
        built = _git(root, "log", "-1", "--format=%H", rev, "--", csv).strip()
        if not built or not files:
            continue
        paths = [str(f.relative_to(root)) for f in files] + list(READER_CODE)
        newer = _git(root, "log", "--format=", "--name-only", f"{built}..{rev}", "--", *paths)
        changed = sorted({line for line in newer.splitlines() if line})
        if changed:
            out.append((name, changed))
    return out


def main() -> int:
    found = stale()
    for name, changed in found:
        print(f"results/{name} is older than {len(changed)} of the policies and policy code "
              f"it reads, e.g. {changed[0]}: rebuild its step")
    if not found:
        print("every result is at least as new as the policies and policy code it reads")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
