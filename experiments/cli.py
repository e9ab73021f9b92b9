"""The ``sacrifice`` command line: ``analytic``, ``evaluate``, ``sweep``, ``compare``,
``benchmark``, ``reproduce``, ``train``. Every subcommand has ``--help``; ``analytic``, ``evaluate``,
``sweep`` and ``compare`` print JSON with ``--json``.

Config overrides are given as ``--set FIELD=VALUE`` (repeatable), e.g.
``--set r_int=3 --set collaboration=basic``; values are Python literals or plain strings.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import shlex
import sys
from pathlib import Path

import numpy as np

from sacrifice_env import analytic
from sacrifice_env.config import PRESETS, make_config
from sacrifice_env.outputs import commit, csv_text, unwritable, write_atomic

from .reproduce import STEPS as REPRODUCE_STEPS

POLICIES = ("fixed", "optimal_fixed", "individual", "adaptive")


# --- argument types ---------------------------------------------------------------------------
def _number(name: str, cast, low: float, strict: bool):
    """An argparse type: ``cast`` of the text, finite, above ``low`` (or at it if not strict)."""
    bound = f"> {low:g}" if strict else f">= {low:g}"

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {cast.__name__} {bound}, got {text!r}") from None
        if not math.isfinite(value) or value < low or (strict and value == low):
            raise argparse.ArgumentTypeError(f"{name} must be {cast.__name__} {bound}, got {value}")
        return value

    return parse


def _override(text: str) -> tuple[str, object]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set takes FIELD=VALUE, got {text!r}")
    field, raw = text.split("=", 1)
    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        value = raw
    return field.strip(), value


def _config(args):
    """The config of --preset and --set, with config errors reported as usage errors."""
    try:
        return make_config(args.preset, **dict(args.set))
    except ValueError as err:
        args.parser.error(str(err))


def _policy(args, cfg):
    from baselines import BASELINES

    if args.policy.endswith(".pt"):
        from train.policy import LearnedPolicy

        try:
            policy = LearnedPolicy(args.policy)
            policy.reset(cfg, 1)  # checks the robot count against the config
        except ValueError as err:
            args.parser.error(str(err))
        return policy
    if args.policy not in POLICIES:
        args.parser.error(f"--policy {args.policy!r} unknown: use one of {list(POLICIES)} or a .pt file")
    if args.policy == "fixed" and args.n_pl is None:
        args.parser.error("--policy fixed needs --n-pl")
    try:
        if args.policy == "fixed":
            policy = BASELINES["fixed"](args.n_pl)
        elif args.policy == "adaptive":
            policy = BASELINES["adaptive"](alpha=args.alpha, rate=args.rate)
        else:
            policy = BASELINES[args.policy]()
        policy.initial_pl(cfg)  # checks the policy against the config before anything runs
    except ValueError as err:
        args.parser.error(str(err))
    return policy


def _add_config_args(p, default_preset):
    p.add_argument("--preset", default=default_preset, choices=sorted(PRESETS),
                   help=f"named configuration (default {default_preset})")
    p.add_argument("--set", type=_override, action="append", default=[], metavar="FIELD=VALUE",
                   help="override one config field (repeatable)")
    p.add_argument("--runs", type=_number("--runs", int, 1, False), default=64,
                   help="swarms simulated per setting, in one batch (default %(default)s)")
    p.add_argument("--seed", type=_number("--seed", int, 0, False), default=0,
                   help="random seed (default 0)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _add_policy_args(p):
    p.add_argument("--policy", default="adaptive",
                   help=f"a baseline ({', '.join(POLICIES)}) or a trained policy file (.pt)")
    p.add_argument("--n-pl", type=_number("--n-pl", int, 0, False),
                   help="number of PLs for --policy fixed")
    p.add_argument("--alpha", type=_number("--alpha", float, 0.0, True), default=1.0,
                   help="adaptive rule's alpha: r_MS = alpha / r_hat (default 1)")
    p.add_argument("--rate", choices=("all", "effective"), default="all",
                   help="adaptive rule's windowed rate: all or effective interactions")


def _write_rows(args, rows: list[dict]) -> bool:
    """Write ``rows`` to ``--out`` (CSV whose provenance line is the exact command and the
    commit) and print them as JSON with ``--json``; True when JSON was printed."""
    if args.out:
        command = "sacrifice " + " ".join(shlex.quote(a) for a in args.argv)
        text = csv_text(rows, f"{command}; commit {commit()}")
        try:
            write_atomic(args.out, text)
        except OSError as err:
            # the work is done: hand the rows over rather than lose them
            print(text, end="")
            args.parser.exit(1, f"{args.parser.prog}: error: could not write --out "
                                f"{args.out!r} ({err.strerror or err}); the CSV is above\n")
    if args.json:
        print(json.dumps(rows, indent=1))
    return args.json


# --- subcommands ------------------------------------------------------------------------------
def cmd_analytic(args) -> int:
    r_int = (np.asarray(sorted(args.r_int), dtype=float) if args.r_int
             else np.geomspace(args.r_int_min, args.r_int_max, args.points))
    N, r_L, tau_p, alpha = args.N, args.r_L, args.tau_p, args.alpha
    if args.certify:
        from sacrifice_env.count_mdp import certified_optimum, count_states

        try:
            count_states(N)
        except ValueError as err:
            args.parser.error(f"--certify: {err}")
    opt = analytic.analytic_optimum(N, r_L, r_int, tau_p)
    rows = []
    for i, r in enumerate(r_int):
        n_int = int(analytic.optimal_fixed_n_pl(N, r_L, r))
        rows.append({
            "r_int": float(r),
            "optimal_pl_fraction": float(analytic.optimal_pl_fraction(N, r_L, r)),
            "optimal_fixed_continuous": float(opt.by_strategy["fixed"][i]),
            "optimal_fixed_n_pl": n_int,
            "optimal_fixed_integer": float(opt.by_strategy["fixed_integer"][i]),
            "individual": float(analytic.individual_switching_productivity(r_L, tau_p)),
            "adaptive": float(analytic.adaptive_productivity(N, r_L, r, tau_p, alpha)),
            "optimum": float(opt.productivity[i]),
            "optimum_strategy": str(opt.strategy[i]),
        })
        if args.certify:
            sol = certified_optimum(N, r_L, float(r), tau_p)
            rows[-1].update(certified_lower=sol.lower, certified_upper=sol.upper)
    if _write_rows(args, rows):
        return 0
    print(f"mean-field model: N={N}, r_L={r_L}/s, tau_p={tau_p} s, adaptive alpha={alpha}")
    print(f"{'r_int':>10s} {'f*':>7s} {'fixed*':>8s} {'N_PL':>5s} {'indiv':>7s} {'adaptive':>9s} "
          f"{'optimum':>8s}  strategy" + ("     certified (all policies)" if args.certify else ""))
    for r in rows:
        certified = (f"  {r['certified_lower']:.7f}-{r['certified_upper']:.7f}"
                     if args.certify else "")
        print(f"{r['r_int']:10.4g} {r['optimal_pl_fraction']:7.4f} {r['optimal_fixed_integer']:8.4f} "
              f"{r['optimal_fixed_n_pl']:5d} {r['individual']:7.4f} {r['adaptive']:9.4f} "
              f"{r['optimum']:8.4f}  {r['optimum_strategy']:<13s}{certified}")
    return 0


def cmd_evaluate(args) -> int:
    from sacrifice_env.evaluate import evaluate, predict

    cfg = _config(args)
    policy = _policy(args, cfg)
    res = evaluate(policy, cfg, args.runs, args.seed, progress=not args.json)
    out = res.as_dict()
    try:
        out["mean_field"] = predict(policy, res.config)
    except ValueError:
        out["mean_field"] = None
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"{policy.name} on {args.preset} {dict(args.set)}: {res.runs} runs, seed {args.seed}")
    s, e = res.steady_summary, res.episode_summary
    print(f"  <Pi/N> steady state {s.mean:.4f} ± {s.ci95:.4f} (95% CI), whole episode "
          f"{e.mean:.4f} ± {e.ci95:.4f}")
    if out["mean_field"] is not None:
        print(f"  mean-field steady state {out['mean_field']:.4f}")
    return 0


def cmd_sweep(args) -> int:
    from .sweep import parse_values, run_sweep

    cfg = _config(args)
    policy = _policy(args, cfg)
    try:
        xs = parse_values(args.x, args.x_values)
        ys = parse_values(args.y, args.y_values)
    except ValueError as err:
        args.parser.error(str(err))
    try:
        rows = run_sweep(policy, cfg, args.x, xs, args.y, ys, args.runs, args.seed,
                         progress=not args.json, ray=args.ray)
    except (ValueError, MemoryError) as err:
        args.parser.error(str(err))
    except RuntimeError as err:  # a point that failed, here or on Ray
        print(f"sacrifice sweep: {err}", file=sys.stderr)
        return 1
    if _write_rows(args, rows):
        return 0
    print(f"{args.x:>12s} {args.y:>12s} {'steady':>8s} {'episode':>8s}")
    for r in rows:
        print(f"{r[args.x]!s:>12.6s} {r[args.y]!s:>12.6s} {r['steady_mean']:8.4f} {r['episode_mean']:8.4f}")
    return 0


def cmd_compare(args) -> int:
    from .compare import compare, print_table, write_outputs

    cfg = _config(args)
    rows = compare(cfg, args.runs, args.seed, alpha=args.alpha, progress=not args.json)
    if args.out_dir:
        try:
            write_outputs(rows, cfg, args, Path(args.out_dir))
        except OSError as err:
            # the work is done: hand the rows over rather than lose them
            print(json.dumps(rows, indent=1))
            args.parser.exit(1, f"{args.parser.prog}: error: could not write to --out-dir "
                                f"{args.out_dir!r} ({err.strerror or err}); the rows are "
                                f"above as JSON\n")
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print_table(rows, cfg, args)
    return 0


def cmd_benchmark(args) -> int:
    from sacrifice_env.tasks import TASKS, task

    from .benchmark import (REFERENCE_POLICIES, print_rows, reference_rows, references,
                            score_policy)

    try:
        tasks = [task(name) for name in (args.tasks or TASKS)]
    except ValueError as err:
        args.parser.error(f"--tasks: {err}")
    if args.list:
        for t in tasks:
            opt = t.optimum()
            ref = "none" if opt is None else f"{opt.value:.4f} ({opt.what})"
            print(f"{t.name:24s} {t.preset:10s} {t.metric:8s} {t.runs} runs, seed {t.seed}; "
                  f"{t.description}; optimum {ref}")
        return 0
    files = [p for p in args.policy if p.endswith(".pt")]
    if files and len(files) != len(args.policy):
        args.parser.error("--policy takes one baseline name or policy files (.pt), not both")
    if not files and (len(args.policy) != 1 or args.policy[0] not in REFERENCE_POLICIES):
        args.parser.error(f"--policy {' '.join(args.policy)!r} unknown: use one of "
                          f"{list(REFERENCE_POLICIES)} or trained policy files (.pt)")
    policies = []
    if files:
        from train.policy import LearnedPolicy

        for f in files:
            try:
                policies.append(LearnedPolicy(f))
            except (OSError, ValueError) as err:
                args.parser.error(f"--policy {f}: {err}")
    try:
        refs = references(tasks, args.references, progress=not args.json)
    except RuntimeError as err:
        print(f"sacrifice benchmark: {err}", file=sys.stderr)
        return 1
    if files:
        label = Path(files[0]).stem
        label = label.rsplit("_seed", 1)[0] if len(files) > 1 else label
        rows = score_policy(label, policies, tasks, refs, progress=not args.json)
    else:
        rows = reference_rows(tasks, refs, args.policy[0])
    if args.out and args.out.endswith(".json"):
        # strict JSON: a score that does not apply is null, not NaN
        plain = [{k: None if isinstance(v, float) and math.isnan(v) else v for k, v in r.items()}
                 for r in rows]
        write_atomic(args.out, json.dumps({"command": "sacrifice " + " ".join(
            shlex.quote(a) for a in args.argv), "commit": commit(), "rows": plain}, indent=1) + "\n")
        if args.json:
            print(json.dumps(plain, indent=1))
            return 0
    elif _write_rows(args, rows):
        return 0
    print_rows(rows)
    return 0


def cmd_reproduce(args) -> int:
    from .reproduce import STEPS, StepsError, reproduce

    try:
        reproduce(Path(args.out_dir), quick=args.quick, steps=args.steps or STEPS, ray=args.ray)
    except RuntimeError as err:
        print(f"sacrifice reproduce: {err}", file=sys.stderr)
        return 1
    except StepsError as err:
        args.parser.error(str(err))
    return 0


def cmd_hardware(args) -> int:
    from .hardware import print_table, run

    rows = run(Path(args.out_dir), runs=args.runs, seed=args.seed)
    print_table(rows)
    print(f"wrote {args.out_dir}/hardware.csv, fig6_formation_modes.png, fig7_walkers.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sacrifice", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("analytic", help="mean-field curves over r_int (paper eqs. 2-8)")
    p.add_argument("--N", type=_number("--N", int, 2, False), default=30, help="robots (default 30)")
    p.add_argument("--r-L", type=_number("--r-L", float, 0.0, True), default=0.04,
                   help="loss rate r_L, 1/s (default 0.04)")
    p.add_argument("--tau-p", type=_number("--tau-p", float, 0.0, True), default=100.0,
                   help="re-localization penalty tau_p, s (default 100)")
    p.add_argument("--alpha", type=_number("--alpha", float, 0.0, True), default=0.01,
                   help="adaptive switching r_MS = alpha / r_int (default 0.01)")
    p.add_argument("--r-int-min", type=_number("--r-int-min", float, 0.0, True), default=1e-3)
    p.add_argument("--r-int-max", type=_number("--r-int-max", float, 0.0, True), default=1e3)
    p.add_argument("--points", type=_number("--points", int, 2, False), default=25)
    p.add_argument("--r-int", type=_number("--r-int", float, 0.0, True), nargs="+",
                   default=None, help="these r_int values instead of the geometric grid")
    p.add_argument("--certify", action="store_true",
                   help="add the certified optimum over all policies of the count MDP "
                        "(sacrifice_env.count_mdp; seconds per point, up to a minute at "
                        "high r_int)")
    p.add_argument("--out", help="CSV to write")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_analytic)

    p = sub.add_parser("evaluate", help="simulate a baseline on a preset with overrides")
    _add_config_args(p, "paper_abm")
    _add_policy_args(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("sweep", help="grid over two config fields (r_int x initial_pl vectorized)")
    _add_config_args(p, "paper_abm")
    _add_policy_args(p)
    p.set_defaults(runs=1)
    p.add_argument("--x", default="r_int", help="first field (default r_int)")
    p.add_argument("--x-values", default="0.3:3000:30:log",
                   help="values: a,b,c or START:STOP:COUNT[:log] (default 0.3:3000:30:log)")
    p.add_argument("--y", default="initial_pl", help="second field (default initial_pl)")
    p.add_argument("--y-values", default="0:29:30", help="values, as --x-values (default 0:29:30)")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run each value of a field the core does not batch (not r_int or "
                        "initial_pl) as a Ray task: auto, local or a cluster's address")
    p.add_argument("--out", help="CSV to write")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("compare", help="analytic optimum vs the baselines, analytic and simulated")
    _add_config_args(p, "meanfield")
    p.add_argument("--alpha", type=_number("--alpha", float, 0.0, True), default=0.01,
                   help="adaptive rule's alpha (default 0.01, the paper's Fig. 4)")
    p.add_argument("--out-dir", default="results", help="where to write the CSV and PNG (default results)")
    p.set_defaults(func=cmd_compare)

    # listed for --help; main() hands "train ..." to train.mappo's own parser
    p = sub.add_parser("benchmark", help="score a policy on every task of the suite "
                                         "(the paper's settings and the scenarios beyond it)")
    p.add_argument("--policy", nargs="+", default=["adaptive"], metavar="P",
                   help="a reference baseline (optimal_fixed, best_fixed_sim, individual, "
                        "adaptive, feedback) or trained policy files (.pt; several are one "
                        "policy's training seeds, pooled); default adaptive")
    p.add_argument("--tasks", nargs="+", metavar="TASK",
                   help="only these tasks (default all; --list shows them)")
    p.add_argument("--list", action="store_true", help="list the tasks and their protocols")
    p.add_argument("--references", default="results/benchmark_references.csv",
                   help="the references' CSV, computed into it where missing "
                        "(default %(default)s)")
    p.add_argument("--out", help="write the rows: a .json file, else CSV")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_benchmark)

    sub.add_parser("train", help="MAPPO / IPPO training (sacrifice train --help)", add_help=False)

    p = sub.add_parser("hardware", help="paper section 6 on the cylinder: formation and ten walkers")
    p.add_argument("--runs", type=_number("--runs", int, 2, False), default=30,
                   help="runs per strategy (default 30, as the paper)")
    p.add_argument("--seed", type=_number("--seed", int, 0, False), default=0)
    p.add_argument("--out-dir", default="results", help="where to write the CSV and PNGs (default results)")
    p.set_defaults(func=cmd_hardware)

    # listed for --help; main() hands "trajectories ..." to the generator's own parser
    sub.add_parser("trajectories", help="generate a trajectory dataset (sacrifice trajectories --help)",
                   add_help=False)

    p = sub.add_parser("reproduce", help="rebuild every table and figure in results/")
    p.add_argument("--out-dir", default="results", help="folder to rebuild (default results)")
    p.add_argument("--quick", action="store_true", help="fewer runs, for a smoke test")
    p.add_argument("--steps", nargs="+", choices=REPRODUCE_STEPS,
                   help="rebuild only these steps (default all); the others' files stay")
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run the learned-policy evaluation's points as Ray tasks: auto, "
                        "local or a cluster's address (see python -m train.sweep --help)")
    p.set_defaults(func=cmd_reproduce)

    for action in sub.choices.values():
        action.set_defaults(parser=action)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["train"]:  # its own argument parser, help included
        from train.mappo import main as train_main

        return train_main(argv[1:], prog="sacrifice train")
    if argv[:1] == ["trajectories"]:
        from sacrifice_env.trajectories import main as trajectories_main

        trajectories_main(argv[1:], prog="sacrifice trajectories")
        return 0
    args = build_parser().parse_args(argv)
    args.argv = argv
    # output paths are checked before any work starts, so that none is lost on the write
    for name, folder in (("out", False), ("out_dir", True)):
        path = getattr(args, name, None)
        problem = path and unwritable(path, folder=folder)
        if problem:
            args.parser.error(f"--{name.replace('_', '-')}: {problem}")
    if getattr(args, "r_int_min", None) is not None and args.r_int_min >= args.r_int_max:
        args.parser.error("--r-int-min must be below --r-int-max")
    try:
        return args.func(args)
    except OSError as err:
        # long jobs write each file atomically as it is made: what was written is whole
        where = getattr(args, "out_dir", None)
        kept = f"; the files written before it are in {where!r}" if where else ""
        args.parser.exit(1, f"{args.parser.prog}: error: could not write "
                            f"{err.filename or ''} ({err.strerror or err}){kept}\n")


if __name__ == "__main__":
    sys.exit(main())
