"""Train the learned policies of ``results/``: MAPPO and IPPO over r_int, several seeds.

    .venv/bin/python -m train.sweep                      # everything (hours on 2 cores)
    .venv/bin/python -m train.sweep --preset meanfield --algo mappo --seeds 0
    .venv/bin/python -m train.sweep --preset cylinder10   # paper section 6.2, MAPPO
    .venv/bin/python -m train.sweep --generalist          # one MAPPO for every r_int
    .venv/bin/python -m train.sweep --dilemma             # individual rewards (scenario 6)
    .venv/bin/python -m train.sweep --task heterogeneous.meanfield   # a task of the suite
    .venv/bin/python -m train.sweep --threads 2 --preset meanfield --algo ippo --seeds 0 \
        --r-int 0.5                                    # one run alone, on both cores

Each (preset, r_int, algorithm, seed) is one ``train.mappo`` run with the settings of
:func:`settings` (on ``meanfield`` MAPPO's runs above the crossover start from a clone of
their point's feedback rule, :func:`from_rule`), checkpointed under ``runs/sweep/<name>/``;
its ``policy.pt`` and ``log.csv`` are then copied to ``results/policies/<name>.pt`` and
``<name>.log.csv``. A point
whose policy is already in ``results/policies/`` is skipped, and an interrupted run resumes
from its last checkpoint, so the command can be stopped and started again at any time.
Each run takes one torch thread (``--threads`` to change it): two sweeps side by side, each
on its own points, use a 2-core machine best; a single run alone goes faster on both.
The spatial preset ``cylinder10`` has no r_int grid: its runs are ``mappo_cylinder10_seed<s>``
in ``results/policies/cylinder10/``; the generalists, trained over the whole r_int range,
are ``mappo_meanfield_general_seed<s>``, started from a clone of
``baselines.RegimeSwitching`` on the paper's columns (``mappo_meanfield_general_obs_seed<s>``
on the config with the observation columns beyond the paper's,
``mappo_meanfield_general_gossip_seed<s>`` with ``memory_gossip`` as well, started from a
clone of that rule on its memory); the individual-reward runs of the sacrifice
dilemma are ``<algo>_meanfield_rint<r>_individual_seed<s>``; runs on a task of
the suite are ``mappo_task_<task>_seed<s>`` in ``results/policies/tasks/``. Evaluating the
trained policies is part of ``sacrifice reproduce`` (``experiments.learned``,
``experiments.hardware``, ``experiments.dilemma``, ``experiments.observations`` and
``experiments.benchmark``).
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import time
from pathlib import Path

import torch

from sacrifice_env import analytic
from sacrifice_env.config import make_config
from sacrifice_env.outputs import write_atomic
from sacrifice_env.points import report
from sacrifice_env.points import run as run_points

from .files import log_of
from .mappo import parse_args, train

# The sweep grids. meanfield: Fig. 4's parameters, dense around the crossover between
# individual switching and fixed PLs (r_int of about 0.7); paper_abm: around its default 10.
R_INT = {
    "meanfield": (0.01, 0.3, 0.5, 0.7, 1.0, 3.0, 100.0),
    "paper_abm": (1.0, 3.0, 10.0, 30.0),
}
SEEDS = (0, 1, 2)
ALGOS = ("mappo", "ippo")

# Training settings per preset, train.mappo's flags (issue #11). Every preset shares one
# recipe, in units of tau_p: whole episodes from the paper's start, a decision
# every tau_p / 50 (2 s on meanfield, 0.2 s on paper_abm), a discount whose horizon is 200
# decisions, GAE at lambda = 0.99 (a lost DR's switch pays off only after tau_p = 50
# decisions, which lambda = 0.95 credits mostly through the critic), and an untrained actor
# that switches with probability 0.08 a decision. 16,000 frames an iteration (32 meanfield
# swarms x 500 decisions, 16 paper_abm swarms x 1,000) in minibatches of 1,024 (16 updates
# an epoch), 40 iterations, evaluated on full episodes every 5, and the actor of the best
# evaluation kept.
RECIPE = {
    "meanfield": ["--train-T", "1000", "--num-envs", "32", "--decision-every", "2"],
    "paper_abm": ["--train-T", "200", "--num-envs", "16", "--decision-every", "0.2"],
}
SHARED = ["--total-iters", "40", "--gamma", "0.995", "--lmbda", "0.99", "--switch-prior", "0.08",
          "--minibatch", "1024", "--select", "best"]
COMMON = ["--eval-every", "5", "--eval-runs", "16", "--tensorboard"]

# The generalists' shared flags (issue #11): meanfield MAPPO whose training swarms each
# draw their r_int log-uniformly from the grid's whole span at every reset, so that, like
# the paper's adaptive rule, it must read the regime from what it observes; `sacrifice
# reproduce` evaluates it at every point of both presets. Twice the iterations of a point,
# evaluated at r_int = 1 and the last actor kept (the best at r_int = 1 alone need not be
# the best overall); the generalists below override the last three.
GENERALIST_BASE = {
    "meanfield": ["--train-set", "r_int_range=(0.01,100)", "--set", "r_int=1.0",
                  "--total-iters", "60", "--eval-every", "10", "--select", "last"],
}
# The generalist again, on the config with the two observation columns beyond the paper's
# (issue #11): a DR's windowed meetings with PLs alone, and the rate of all its meetings
# under a memory of 500 s (2.5 windows), from which a robot can read r_int better than
# from its window. experiments.observations evaluates it beside the committed generalist.
# Ten times the entropy bonus: at 0.001 two of three seeds kept a pool of PLs at r_int 0.3
# and 0.5 (0.60-0.73 of the optimum); at 0.01 all three switch individually at 0.3
# (0.96-0.99) and the floor over the sweep's points moved from r_int 0.3 (0.649) to 1
# (0.732), README "More observations". Their last entropies are alike under both bonuses.
GENERAL_OBS = "general_obs"
GENERALIST_OBS = {
    "meanfield": [*GENERALIST_BASE["meanfield"], "--set", "observe_corrective=True",
                  "--set", "tau_memory=500.0", "--entropy", "0.01"],
}

# The generalist a third time, on that config with memory_gossip as well (robots that meet
# share their memories, so that a swarm pools its estimate of r_int; the dynamics are the
# paper's), started from the hand rule that reads that estimate (issue #11): the actor is
# first fit to baselines.RegimeSwitching as experiments.observations builds it (the
# learned tables' feedback rules at r_int 1, 3 and 100, results/feedback_search.csv, and
# the crossover sqrt(0.7 * 1)) by behaviour cloning, 120 passes, then MAPPO moves it. The
# clone alone, at its worst point (r_int 1 or 0.7; 128 runs of seed 1001): 15 passes (the
# default) 0.798 on seed 0; 60 passes 0.940 and 0.912 on seeds 0 and 1; 120 passes 0.955,
# 0.955 and 0.927 on seeds 0-2. Measured on seed 0 and not kept: from scratch 0.714 at
# r_int 1; from the 60-pass clone at train.mappo's lr 1e-3 and the entropy bonus 0.01, the
# crossover moved back and forth between evaluations and the last actors fell to
# 0.53-0.70 at 0.5-0.7; at 3e-4 (linear schedule) and 0.001, 0.929 at worst; at 1e-4 and
# 0.001, 0.952. At 1e-4 the last actors of seeds 1 and 2 still drifted, to 0.725 at r_int 1
# and 0.812 at 0.7 (from the 120-pass clone seed 1 too, to 0.76 at r_int 1 by iteration
# 25), so the actor kept is the one with the highest worst point over the sweep's r_int,
# each scored on 32 runs of one seed of its own (README "More observations").
GENERAL_GOSSIP = "general_gossip"
IMITATED = {"pools": {1.0: (1.0, 0.005, 0.015), 3.0: (0.1, 0.01, 0.08),
                      100.0: (0.1, 0.04, 0.24)},
            "crossover": 0.7 ** 0.5}
# How the cloned generalists go on from their clone: MAPPO at a tenth of the learning rate,
# evaluated at every point of the sweep every 5 iterations, the actor with the highest
# worst point kept.
# How every run that starts from a clone goes on (the generalists' and from_rule's): 120
# passes of cloning, the critic alone for 5 iterations, then MAPPO at a tenth of the lr.
CLONE_START = ["--imitate-epochs", "120", "--critic-warmup", "5", "--advantage-norm", "swarm",
               "--lr", "1e-4"]
FROM_CLONE = [*CLONE_START, "--entropy", "0.001",
              "--eval-r-int", *(f"{r:g}" for r in R_INT["meanfield"]), "--eval-every", "5",
              "--select", "best", "--select-by", "worst", "--select-runs", "32"]
GENERALIST_GOSSIP = {
    "meanfield": [*GENERALIST_OBS["meanfield"], "--set", "memory_gossip=True",
                  "--imitate", repr(IMITATED), *FROM_CLONE],
}

# The paper's generalist (issue #11): the generalists' shared flags on the paper's
# observation columns alone, its actor first fit, as the gossip generalist's is, to
# baselines.RegimeSwitching, here on those columns (estimate="window": r_hat from the 200 s
# window, every robot switching individually below the crossover, IMITATED's pools above
# it), then moved by MAPPO as FROM_CLONE says, for 30 iterations (the gossip generalist
# kept iterations 10, 10 and 35 of 60). The window's count is too noisy near the crossover, so
# the rule's crossover sits above it, at WINDOW_CROSSOVER, where the sweep's r_int 1 swarm
# switches individually (0.81 of the optimum at best) and its r_int 3 swarm keeps a pool;
# among 0.837, 1.4, 1.7, 2 and 2.2 it has the highest second-worst point over the sweep's
# r_int, the worst (r_int 1) being alike at 1.7 and 2 (64 runs of seed 1001 a point: 0.794
# and 0.795, r_int 3 0.985 and 0.944; 0.837 gives 0.72 at r_int 1 and 2.2 0.87 at 3, 32
# runs). Before (from scratch, the shared flags alone) it kept a pool of PLs at r_int 0.3
# and 0.5, 0.77 and 0.71 of the optimum (results/README.md at 0caaf31).
GENERAL = "general"
WINDOW_CROSSOVER = 1.7
IMITATED_WINDOW = {**IMITATED, "crossover": WINDOW_CROSSOVER, "estimate": "window"}
GENERALIST = {
    "meanfield": [*GENERALIST_BASE["meanfield"], "--imitate", repr(IMITATED_WINDOW),
                  *FROM_CLONE, "--total-iters", "30"],
}

GENERALISTS = (GENERAL, GENERAL_OBS, GENERAL_GOSSIP)

# The entropy bonus by the regime of the point (issue #11): ten times the shared one (0.01
# against train.mappo's 0.001) where the point's analytic optimum is individual switching
# (eqs. 1-3 and 6: meanfield r_int 0.01-0.7, paper_abm 1 and 3), for IPPO on both presets
# and for MAPPO on meanfield. On meanfield at 0.001 single seeds kept a pool of PLs where
# none is best: IPPO at r_int 0.5 (0.751 of the optimum; at 0.01 the three seeds of every
# such point reach 0.94-0.98), MAPPO at 0.7 (seeds 0 and 2, 0.955 and 0.954 on 512 runs of
# seed 1001; 0.976 and 0.965 with the bonus). Below 0.7 the bonus costs MAPPO 0.0005-0.004
# of the optimum pooled, and the floor of its four points rises from 0.960 to 0.969 (the
# same runs). On paper_abm IPPO's three seeds pool 0.922 of the mean-field optimum at r_int
# 1 against 0.930 with 0.001, and 0.921 at 3 against 0.830, where the shared bonus left seed
# 1 in a pool (0.634; the learned tables, seed 7); MAPPO keeps 0.001 there: with the bonus
# all six of its runs at r_int 1 and 3 ended in the swarm's lockstep individual switching,
# 0.2421-0.2428 on the tables' runs, where the committed seed 2 keeps an early actor at
# 0.2452 and 0.2547 (README, the MAPPO bullet). Where the optimum is a pool
# the bonus stays at 0.001: there ten times the bonus took an IPPO seed at meanfield r_int
# 1 from its pool to individual switching (0.98 -> 0.78 of the optimum); README, the IPPO
# and MAPPO bullets of the recipe.
INDIVIDUAL_ENTROPY = ["--entropy", "0.01"]

# MAPPO's per-point meanfield runs choose their actor on 256 runs of one seed (issue #11):
# the periodic evaluation's 16 runs scatter by about 7% of the optimum at r_int 0.5 (95%),
# as much as a run's actors differ from iteration 20 on, and the 16-run choice kept an actor
# 0.018 of the optimum below the run's best on 256 runs in one of four runs rescored. Rerun
# with it, the 21 runs kept another actor in 13, which gain 0.0038 of the optimum on average
# on the tables' runs. It costs about 15 s an evaluation (2 minutes a run). IPPO's runs,
# already near the 10 minutes, and the other presets, whose evaluations cost more,
# keep the 16-run choice.
MAPPO_MEANFIELD_SELECT = ["--select-runs", "256"]

# Above the crossover (meanfield r_int 1, 3 and 100, where a pool of PLs is the optimum)
# MAPPO's per-point runs start, like the generalists, from a clone of the point's own
# feedback rule (IMITATED's pools, every robot in the pool regime), 120 passes, then MAPPO
# at a tenth of the learning rate (issue #11). From scratch PPO found a pool that wanders
# more (pool.csv: 1.7 PLs of standard deviation at r_int 3, the rule's 1.1) and stopped
# 0.016 and 0.012 of the optimum short of the rule at r_int 1 and 3 (three seeds, the
# tables' runs); from the clone the three seeds reach 0.995 and 0.997 there. At 100 it
# changes nothing measurable (0.990 against 0.990), kept so that the regime has one recipe.
def from_rule(r_int: float) -> list[str]:
    """train.mappo's flags that start a run at ``r_int`` from its feedback rule's clone."""
    imitated = {"pools": {r_int: IMITATED["pools"][r_int]}, "crossover": 0.001,
                "estimate": "window"}
    return ["--imitate", repr(imitated), *CLONE_START]


def optimum_strategy(preset: str, r_int: float) -> str:
    """The family of the analytic optimum at a point of the sweep (``Optimum.strategy``)."""
    cfg = make_config(preset, r_int=r_int)
    return str(analytic.analytic_optimum(cfg.N, cfg.r_L, r_int, cfg.tau_p).strategy)


# The spatial preset of paper section 6.2 (no r_int: its robots meet by line of sight),
# MAPPO only, its policies in results/policies/cylinder10/: the same recipe, whole 200 s
# episodes and a decision every tau_p / 50 = 0.4 s, 32 swarms x 500 decisions an iteration.
# Its periodic evaluation (and so --select best) is on the last half of the episode, like
# every other; section 6 reports whole episodes.
SPATIAL = {"cylinder10": ["--train-T", "200", "--num-envs", "32", "--decision-every", "0.4"]}
SPATIAL_ALGOS = ("mappo",)


# The sacrifice dilemma (issue #14, scenario 6): the recipe with reward="individual", each
# robot rewarded for its own productivity instead of the swarm's, at one point each side of
# the crossover (0.3, where individual switching is the optimum, and 3, where a pool of PLs
# is), MAPPO and IPPO. MAPPO's critic then needs a value per robot: the agent-specific
# global state (its own observation beside the swarm's mean) instead of the mean alone.
INDIVIDUAL = "individual"
DILEMMA = {"meanfield": (0.3, 3.0)}
DILEMMA_FLAGS = {"mappo": ["--set", "reward=individual", "--critic-input", "agent"],
                 "ippo": ["--set", "reward=individual"]}


# Policies trained on one task of the suite (issue #14): MAPPO with its preset's recipe on
# the task's config, which `sacrifice benchmark` scores on that task beside the generalist.
# heterogeneous.meanfield: can a policy that reads each robot's factors pick who sacrifices?
TASK_RUNS = ("heterogeneous.meanfield",)
TASK_PREFIX = "task:"


def task_point(name: str) -> str:
    """The sweep's r_int slot of a run trained on the suite's task ``name``."""
    return TASK_PREFIX + name


def _task_of(r_int) -> str | None:
    if isinstance(r_int, str) and r_int.startswith(TASK_PREFIX):
        return r_int[len(TASK_PREFIX):]
    return None


def settings(algo: str, preset: str, r_int: float | str | None = None,
             reward: str = "team") -> list[str]:
    """train.mappo's flags for one (algorithm, preset, r_int, reward) of the sweep (a later
    flag overrides an earlier one); ``r_int`` is :func:`task_point` for a task's run."""
    name = _task_of(r_int)
    if name is not None:
        from sacrifice_env.tasks import task

        fields = task(name).fields
        flags = [*RECIPE[preset], *SHARED, *COMMON]
        for key, value in fields.items():
            flags += ["--set", f"{key}={value!r}"]
        if "T" in fields:  # whole episodes of the task's own length
            flags += ["--train-T", f"{fields['T']!r}"]
        return flags
    if r_int == GENERAL:
        return [*RECIPE[preset], *SHARED, *COMMON, *GENERALIST[preset]]
    if r_int == GENERAL_OBS:
        return [*RECIPE[preset], *SHARED, *COMMON, *GENERALIST_OBS[preset]]
    if r_int == GENERAL_GOSSIP:
        return [*RECIPE[preset], *SHARED, *COMMON, *GENERALIST_GOSSIP[preset]]
    if reward == INDIVIDUAL:
        return [*RECIPE[preset], *SHARED, *COMMON, *DILEMMA_FLAGS[algo]]
    flags = [*(RECIPE | SPATIAL)[preset], *SHARED, *COMMON]
    # the bonus by the point's regime; without an r_int (the flags every point shares) none
    individual = (preset in R_INT and r_int is not None
                  and optimum_strategy(preset, r_int) == "individual")
    if individual and (algo == "ippo" or preset == "meanfield"):
        flags += INDIVIDUAL_ENTROPY
    if algo == "mappo" and preset == "meanfield":
        flags += MAPPO_MEANFIELD_SELECT
        if r_int in IMITATED["pools"]:
            flags += from_rule(r_int)
    return flags


def run_name(algo: str, preset: str, r_int: float | str | None, seed: int,
             reward: str = "team") -> str:
    if r_int in GENERALISTS:
        return f"{algo}_{preset}_{r_int}_seed{seed}"
    if _task_of(r_int) is not None:
        return f"{algo}_task_{_task_of(r_int)}_seed{seed}"
    if r_int is None:
        return f"{algo}_{preset}_seed{seed}"
    tag = f"_{INDIVIDUAL}" if reward == INDIVIDUAL else ""
    return f"{algo}_{preset}_rint{r_int:g}{tag}_seed{seed}"


def point_argv(algo: str, preset: str, r_int: float | str | None, seed: int, out: Path,
               extra: list[str] = (), reward: str = "team") -> list[str]:
    """train.mappo's command line for one point of the sweep, its run written to ``out``."""
    argv = ["--preset", preset, "--seed", str(seed), "--out", str(out)]
    if r_int is not None and r_int not in GENERALISTS and _task_of(r_int) is None:
        argv += ["--set", f"r_int={r_int!r}"]
    argv += [*settings(algo, preset, r_int, reward), *extra]
    if algo == "ippo":
        argv.append("--no-mappo")
    return argv


def train_point(algo: str, preset: str, r_int: float | str | None, seed: int, policies: Path,
                work: Path, extra: list[str] = (), reward: str = "team") -> Path:
    """Train one point (or resume it) and copy its policy into ``policies``."""
    name = run_name(algo, preset, r_int, seed, reward)
    if r_int is None or _task_of(r_int) is not None:
        policies = policies / (preset if r_int is None else "tasks")
        policies.mkdir(parents=True, exist_ok=True)
    target = policies / f"{name}.pt"
    if target.exists():
        return target
    out = work / name
    argv = point_argv(algo, preset, r_int, seed, out, extra, reward)
    if (out / "checkpoint.pt").exists():
        argv.append("--resume")
    train(parse_args(argv))
    write_atomic(log_of(target), (out / "log.csv").read_text())
    tmp = policies / f".{name}.pt.tmp"
    shutil.copyfile(out / "policy.pt", tmp)
    tmp.replace(target)
    return target


def sweep_point(algo: str, preset: str, r_int, seed: int, policies: str, work: str,
                extra: tuple[str, ...] = (), reward: str = "team", threads: int = 1) -> dict:
    """One point of the sweep on ``threads`` threads (one by default: two runs at a time
    use a 2-core machine best), here or in a Ray worker: trains it (or finds it done) and
    returns its files, so that the caller can keep them where it runs."""
    torch.set_num_threads(threads)
    start = time.perf_counter()
    Path(policies).mkdir(parents=True, exist_ok=True)
    target = train_point(algo, preset, r_int, seed, Path(policies), Path(work), list(extra),
                         reward)
    return {"name": str(target.relative_to(policies)), "policy": target.read_bytes(),
            "log": log_of(target).read_text(), "seconds": time.perf_counter() - start}


def _keep(policies: Path, files: dict) -> Path:
    """Write a point's files under ``policies`` unless they are there already (a Ray
    worker on another machine trained them): the log first, the policy last."""
    target = policies / files["name"]
    if not target.exists() or target.read_bytes() != files["policy"]:
        target.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(log_of(target), files["log"])
        tmp = target.with_name(f".{target.name}.tmp")
        tmp.write_bytes(files["policy"])
        tmp.replace(target)
    return target


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m train.sweep",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", choices=sorted(R_INT) + sorted(SPATIAL), action="append",
                        help="presets to train (repeatable; default all)")
    parser.add_argument("--algo", choices=ALGOS, action="append",
                        help="algorithms (repeatable; default both)")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    parser.add_argument("--r-int", type=float, nargs="+", default=None,
                        help="only these r_int values of the grid")
    parser.add_argument("--generalist", action="store_true",
                        help="only the generalists (one MAPPO policy for every r_int, on the "
                             "paper's observations, on the config with the two columns "
                             "beyond them, and on that config with memory_gossip)")
    parser.add_argument("--task", nargs="+", metavar="NAME", choices=TASK_RUNS, default=None,
                        help="only MAPPO on these tasks of the suite (choices: "
                             f"{', '.join(TASK_RUNS)}), in results/policies/tasks/")
    parser.add_argument("--dilemma", action="store_true",
                        help="only the individual-reward runs of the sacrifice dilemma "
                             "(meanfield r_int "
                             f"{', '.join(f'{r:g}' for r in DILEMMA['meanfield'])}, "
                             "MAPPO and IPPO)")
    parser.add_argument("--policies", default="results/policies", help="where policies go")
    parser.add_argument("--work", default="runs/sweep", help="checkpoints of the runs")
    parser.add_argument("--train-args", default="", metavar="FLAGS",
                        help="train.mappo flags added to every run's settings, e.g. "
                             "\"--total-iters 5\" for a quick look (they override the recipe)")
    parser.add_argument("--threads", type=int, default=1, metavar="N",
                        help="torch threads of each run (default 1, for two runs at a time "
                             "on two cores; all the cores for a single run alone)")
    parser.add_argument("--ray", metavar="ADDRESS", default=None,
                        help="run the points as Ray tasks, one CPU each: auto (the cluster "
                             "this machine is in), local (a new Ray on this machine) or a "
                             "cluster's address; default: one after the other here")
    args = parser.parse_args(argv)
    if args.threads < 1:  # as train.mappo checks its counts
        parser.error(f"--threads {args.threads} out of range: must be >= 1")
    if args.ray is not None and args.threads != 1:
        parser.error(f"--threads {args.threads} with --ray: a Ray task holds one CPU, so its "
                     "run takes one thread")
    policies, work = Path(args.policies), Path(args.work)
    policies.mkdir(parents=True, exist_ok=True)
    presets = args.preset or sorted(R_INT) + sorted(SPATIAL)
    points = [(a, p, r, s, "team") for p in presets if p in R_INT for s in args.seeds
              for a in (args.algo or ALGOS) for r in R_INT[p]
              if args.r_int is None or r in args.r_int]
    if args.r_int is None:  # --r-int picks points of the grid only, like the others below
        points += [(a, p, r, s, INDIVIDUAL) for p in presets if p in DILEMMA for s in args.seeds
                   for a in (args.algo or ALGOS) for r in DILEMMA[p]]
    if args.r_int is None:
        points += [(a, p, None, s, "team") for p in presets if p in SPATIAL for s in args.seeds
                   for a in (args.algo or SPATIAL_ALGOS)]
    if args.r_int is None:
        points += [("mappo", p, GENERAL, s, "team") for p in presets if p in GENERALIST
                   for s in args.seeds if "mappo" in (args.algo or ALGOS)]
        points += [("mappo", p, GENERAL_OBS, s, "team") for p in presets if p in GENERALIST_OBS
                   for s in args.seeds if "mappo" in (args.algo or ALGOS)]
        points += [("mappo", p, GENERAL_GOSSIP, s, "team") for p in presets
                   if p in GENERALIST_GOSSIP for s in args.seeds
                   if "mappo" in (args.algo or ALGOS)]
    if args.r_int is None and "mappo" in (args.algo or ALGOS):
        from sacrifice_env.tasks import task

        points += [("mappo", task(name).preset, task_point(name), s, "team")
                   for name in TASK_RUNS for s in args.seeds
                   if task(name).preset in presets]
    if sum((args.generalist, args.dilemma, args.task is not None)) > 1:
        parser.error("--generalist, --dilemma and --task each select a part of the sweep: "
                     "give one")
    if args.generalist:
        points = [pt for pt in points if pt[2] in GENERALISTS]
    if args.dilemma:
        points = [pt for pt in points if pt[4] == INDIVIDUAL]
    if args.task is not None:
        points = [pt for pt in points if _task_of(pt[2]) in args.task]
    if args.r_int is not None and not points:
        parser.error(f"--r-int: none of {args.r_int} is in the grids {R_INT}")
    # absolute paths: a Ray worker need not start in this folder
    extra = tuple(shlex.split(args.train_args))
    todo = [(a, p, r, s, str(policies.resolve()), str(work.resolve()), extra, reward,
             args.threads) for a, p, r, s, reward in points]
    outcomes = run_points(sweep_point, todo, ray=args.ray, desc="training runs")
    for i, outcome in enumerate(outcomes, 1):
        if outcome.ok:
            path = _keep(policies, outcome.value)
            print(f"[{i}/{len(points)}] {path} ({outcome.value['seconds']:.0f} s)", flush=True)
    if report(outcomes, "training run"):
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
