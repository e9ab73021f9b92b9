"""MAPPO (centralised critic) and IPPO (``--no-mappo``) on the sacrifice env, from TorchRL's parts.

    .venv/bin/python -m train.mappo --preset meanfield --set r_int=1.0 --total-iters 50

One shared-parameter actor for every robot (``MultiAgentMLP``, decentralised), a critic
that sees every robot's observation (MAPPO) or only its own (IPPO), TorchRL's ``Collector``,
GAE and ``ClipPPOLoss``. Each iteration collects whole episodes (the collector resets every
iteration), so a checkpoint at an iteration boundary holds everything a resumed run needs:
networks, optimiser, the env's and torch's generator states. Checkpoints and the CSV log
are written atomically; ``--resume`` continues from the last checkpoint and, on CPU, gives
the same numbers as a run that was never interrupted, where torch's version and its CPU
kernels are the checkpoint's (:func:`machine`; it warns where they are not).
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import inspect
import io
import json
import math
import sys
import time
import warnings
from pathlib import Path

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from sacrifice_env import PRESETS, make_config
from sacrifice_env.evaluate import evaluate
from sacrifice_env.outputs import unwritable, write_atomic
from sacrifice_env.torchrl_env import REWARD_SCALES, SacrificeEnv, check_reward_scale

from . import files
from .args import (ADVANTAGE_NORMS, CRITIC_INPUTS, LR_SCHEDULES, OBS_SCALES, SELECT_BY,
                   SELECTIONS, Args, decision_steps, saved_args)
from .networks import actor_columns, build_modules

# torchrl 0.14 registers the policy's transforms with the env unless told not to; 0.11 (the
# version BenchMARL needs) has no such option and does not
_COLLECTOR_OPTIONS = ({"auto_register_policy_transforms": False}
                      if "auto_register_policy_transforms"
                      in inspect.signature(Collector.__init__).parameters else {})

# log columns that measure the machine, not the training (they differ between reruns)
TIMING_KEYS = ("collect_fps", "train_fps", "seconds")


def machine() -> dict:
    """What decides a run's float rounding on CPU besides its arguments: torch's version and
    the CPU kernels torch dispatches to (on x86 AVX512 or AVX2, which the environment
    variable ``ATEN_CPU_CAPABILITY`` can pick). Runs agree bit for bit only where both do;
    checkpoints and policy files record them as ``"machine"``."""
    return {"torch": str(torch.__version__),  # a str: weights_only loading refuses TorchVersion
            "cpu_capability": str(torch.backends.cpu.get_cpu_capability())}


def _warn_other_machine(saved: dict | None, path: Path) -> None:
    """Warn when a checkpoint was written under other kernels than this process has."""
    now = machine()
    if not saved or all(saved.get(k) == v for k, v in now.items()):
        return
    changed = ", ".join(f"{k} {saved.get(k)!r} -> {v!r}" for k, v in now.items()
                        if saved.get(k) != v)
    hint = ""
    if saved.get("cpu_capability") not in (None, now["cpu_capability"]):
        hint = (f"; ATEN_CPU_CAPABILITY={str(saved['cpu_capability']).lower()} picks the "
                f"checkpoint's kernels where this CPU has them")
    warnings.warn(f"checkpoint {str(path)!r} was written with other kernels ({changed}): the "
                  f"resumed run will round differently from an uninterrupted one and drift "
                  f"from it{hint}", stacklevel=3)


def parse_args(argv=None, prog: str = "python -m train.mappo") -> Args:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                                help=f"{_help(f.name)} (default {f.default})")
        elif f.name == "preset":
            parser.add_argument(flag, choices=sorted(PRESETS), default=f.default,
                                help=f"{_help(f.name)} (default {f.default})")
        elif f.name == "eval_r_int":
            # "extend": a repeated flag adds its rates to the earlier ones' instead of
            # silently replacing them
            parser.add_argument(flag, type=float, nargs="+", action="extend", default=None,
                                metavar="R", help=_help(f.name))
        elif f.name in ("set", "train_set", "actor_drop"):
            parser.add_argument(flag, action="append", default=None,
                                metavar="FIELD" if f.name == "actor_drop" else "FIELD=VALUE",
                                help=_help(f.name))
        elif f.name in ("obs_scale", "critic_input", "select", "advantage_norm", "reward_scale",
                        "lr_schedule", "select_by"):
            choices = {"obs_scale": OBS_SCALES, "critic_input": CRITIC_INPUTS,
                       "select": SELECTIONS, "advantage_norm": ADVANTAGE_NORMS,
                       "reward_scale": REWARD_SCALES, "lr_schedule": LR_SCHEDULES,
                       "select_by": SELECT_BY}[f.name]
            parser.add_argument(flag, choices=choices, default=f.default,
                                help=f"{_help(f.name)} (default {f.default})")
        else:
            cast = {"int": int, "float": float, "str": str}[f.type]
            parser.add_argument(flag, type=cast, default=f.default,
                                help=f"{_help(f.name)} (default {f.default})")
    parsed = {k: v for k, v in vars(parser.parse_args(argv)).items() if v is not None}
    args = Args(**parsed)
    for name in ("num_envs", "total_iters", "epochs", "minibatch", "hidden", "checkpoint_every",
                 "eval_runs", "imitate_epochs"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.select_runs < 0:
        parser.error("--select-runs must be >= 0")
    if args.select_runs and args.select != "best":
        parser.error("--select-runs needs --select best (it scores the candidates of that choice)")
    if args.select_by != "mean" and not (args.select == "best" and args.eval_r_int):
        parser.error("--select-by worst needs --select best and --eval-r-int (it compares the "
                     "evaluations' lowest fraction over those rates)")
    if (args.eval_every < 0 or args.train_T < 0 or args.decision_every < 0
            or args.critic_warmup < 0):
        parser.error("--eval-every, --train-T, --decision-every and --critic-warmup must be "
                     ">= 0")
    if args.imitate:
        from .imitate import parse as parse_imitate

        try:
            parse_imitate(args.imitate)
        except ValueError as err:
            parser.error(str(err))
    if args.select == "best" and not args.eval_every:
        parser.error("--select best needs --eval-every > 0 (it picks among the evaluations)")
    if not 0 < args.switch_prior < 1:
        parser.error("--switch-prior must be in (0, 1)")
    # gamma < 1: the reward is scaled by (1 - gamma) so that values stay in [0, 1]
    if not 0 < args.gamma < 1:
        parser.error("--gamma must be in (0, 1)")
    for name, low, high in (("lmbda", 0, 1), ("clip", 0, 1)):
        if not low < getattr(args, name) <= high:
            parser.error(f"--{name} must be in ({low}, {high}]")
    if not (args.lr > 0 and args.entropy >= 0):
        parser.error("--lr must be > 0 and --entropy >= 0")
    if args.eval_r_int and not args.eval_every:
        parser.error("--eval-r-int needs --eval-every > 0 (it adds points to the evaluations)")
    try:
        cfg, train_cfg = _configs(args)
        for r_int in args.eval_r_int:
            cfg.replace(r_int=r_int)
        check_reward_scale(args.reward_scale, train_cfg)
    except ValueError as err:
        parser.error(str(err))
    if args.eval_r_int and cfg.interactions == "spatial":
        parser.error("--eval-r-int applies to well-mixed presets: this config's robots meet "
                     "by line of sight, and no analytic optimum per r_int applies")
    try:
        actor_columns(cfg.obs_fields, args.actor_drop)
    except ValueError as err:
        parser.error(f"--actor-drop: {err}")
    if args.imitate:  # the rule says which columns it reads
        from .imitate import rule as imitated

        try:
            imitated(parse_imitate(args.imitate)).reset(cfg, 1)
        except ValueError as err:
            parser.error(f"--imitate: {err}")
    if cfg.obs_fields != train_cfg.obs_fields:
        parser.error("--train-set: the training config's observations "
                     f"({len(train_cfg.obs_fields)} columns) must be the evaluated config's "
                     f"({len(cfg.obs_fields)}): give r_L_factor / tau_p_factor, "
                     "observe_corrective and tau_memory to both or neither (--set)")
    if args.mappo and args.critic_input != "agent" and "individual" in (cfg.reward,
                                                                         train_cfg.reward):
        parser.error(f"--critic-input {args.critic_input} gives every robot one value, but "
                     "reward='individual' gives each robot its own; use --critic-input agent")
    problem = unwritable(args.out, folder=True)
    if problem:
        parser.error(f"--out: {problem}")
    return args


def _help(name: str) -> str:
    # argparse formats help with %, so a literal one must be doubled
    return Args.__doc_fields__[name].replace("%", "%%")


def _configs(args: Args):
    """The config the policy is for (and evaluated on), and the training env's config."""
    cfg = make_config(args.preset, **_overrides(args.set))
    train_fields = _overrides(args.train_set)
    if args.train_T:
        train_fields["T"] = args.train_T
    return cfg, cfg.replace(**train_fields)


def _overrides(items: list[str]) -> dict:
    import ast

    out = {}
    for item in items:
        name, eq, raw = item.partition("=")
        if not eq:
            raise ValueError(f"--set takes FIELD=VALUE, got {item!r}")
        try:
            out[name] = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            out[name] = raw
    return out


def _save(path: Path, payload: dict) -> None:
    buf = io.BytesIO()
    torch.save(payload, buf)
    write_atomic(path, buf.getvalue())


def train(args: Args) -> list[dict]:
    """Run (or resume) training; returns the log rows of every iteration so far."""
    out = Path(args.out)
    cfg, train_cfg = _configs(args)
    per_decision = decision_steps(args, cfg.dt)
    env = SacrificeEnv(batch_size=args.num_envs, config=train_cfg, decision_steps=per_decision,
                       reward_scale=args.reward_scale)
    actor, critic = build_modules(cfg.N, args, cfg.window, train_cfg.obs_fields)
    if args.imitate and not args.resume:  # a resumed run's actor comes from its checkpoint
        from .imitate import clone, parse

        history = clone(actor, parse(args.imitate), train_cfg, args.num_envs, per_decision,
                        args.imitate_epochs, args.seed)
        print(json.dumps({"imitate_cross_entropy": history}))
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=args.clip,
                       entropy_coeff=args.entropy,
                       normalize_advantage=args.advantage_norm == "batch")
    # the advantages are normalised over robots as well as frames, on purpose: the robots
    # share one team reward and one actor; TorchRL warns about that on every update
    warnings.filterwarnings("ignore", message="You requested advantage normalization",
                            category=UserWarning)
    loss.set_keys(reward=("agents", "reward"), action=("agents", "action"),
                  sample_log_prob=("agents", "action_log_prob"),
                  value=("agents", "state_value"), done=("agents", "done"),
                  terminated=("agents", "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)
    # stepped once an iteration: iteration k (from 1) updates at lr (1 - (k - 1) / total_iters)
    schedule = (torch.optim.lr_scheduler.LinearLR(optim, start_factor=1.0, end_factor=0.0,
                                                  total_iters=args.total_iters)
                if args.lr_schedule == "linear" else None)

    start_iter, rows, best = 0, [], None
    ckpt_path = out / "checkpoint.pt"
    ckpt = None
    if args.resume:
        if not ckpt_path.exists():
            raise files.FileFormatError(f"--resume: no checkpoint at {str(ckpt_path)!r}")
        ckpt = files.load(ckpt_path, "checkpoint")
        _check_resumable(ckpt["args"], args)
        _warn_other_machine(ckpt.get("machine"), ckpt_path)
        files.load_into(loss, ckpt["loss"], ckpt_path, "the networks' state")
        try:
            optim.load_state_dict(ckpt["optim"])
            if schedule is not None:
                schedule.load_state_dict(ckpt["schedule"])
            start_iter, rows = int(ckpt["iteration"]), list(ckpt["log"])
        except (RuntimeError, KeyError, ValueError, TypeError) as err:
            first = (str(err).strip().splitlines() or [type(err).__name__])[0]
            raise files.FileFormatError(f"checkpoint file {str(ckpt_path)!r} does not fit "
                                        f"these networks ({first})") from None
        best = ckpt.get("best")
        if best is not None and "score" not in best:  # checkpoints before --eval-r-int
            best["score"] = best.pop("eval_steady")
    if start_iter >= args.total_iters:
        return rows

    n_decisions = -(-train_cfg.n_steps // per_decision)  # env steps per episode
    frames = args.num_envs * n_decisions
    # the team reward per decision is k dt/T times the not-lost fraction; times the
    # decisions per episode it is the fraction itself, and times (1 - gamma) the discounted
    # return is a weighted mean of it, in [0, 1], which suits the critic's output
    reward_scale = n_decisions * (1.0 - args.gamma)
    env.set_seed(args.seed)
    collector = Collector(env, actor, frames_per_batch=frames,
                          total_frames=frames * (args.total_iters - start_iter),
                          reset_at_each_iter=True, **_COLLECTOR_OPTIONS)
    # generator states last, so that nothing done while building the collector shifts them
    if ckpt is not None:
        env._generator.set_state(ckpt["env_rng"])
        torch.set_rng_state(ckpt["torch_rng"])
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(),
                          batch_size=min(args.minibatch, frames))
    out.mkdir(parents=True, exist_ok=True)
    logger = _tensorboard(out) if args.tensorboard else None
    baseline = _baseline_row(cfg, args) if args.eval_every else {}
    t_collect = time.perf_counter()
    for it, batch in enumerate(collector, start=start_iter):
        t0 = time.perf_counter()
        collect_seconds = t0 - t_collect
        productivity = batch["next", "agents", "reward"].mean().item() * n_decisions
        steady = batch["next", "agents", "reward"][:, n_decisions // 2:]
        batch["next", "agents", "reward"] = batch["next", "agents", "reward"] * reward_scale
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        if args.advantage_norm == "swarm":
            batch["advantage"] = _standardise_per_swarm(batch["advantage"])
        buffer.empty()
        flat = batch.reshape(-1)
        buffer.extend(flat)
        # the loss before and after the update on one minibatch's worth of the batch, every
        # k-th frame (all swarms, the whole episode): on the whole batch the two passes
        # took 2.4-3 s of an IPPO iteration of 17-22 s on paper_abm (bench/train_cost.py)
        probe = flat[::max(1, frames // buffer.batch_size)].clone()
        loss_before = _probe_loss(loss, probe)
        totals = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0, "entropy": 0.0}
        n_updates, lr = 0, optim.param_groups[0]["lr"]
        for _ in range(args.epochs):
            for _ in range(max(1, frames // buffer.batch_size)):
                values = loss(buffer.sample())
                total = values["loss_critic"]
                if it >= args.critic_warmup:  # else the actor stays as it starts
                    total = total + values["loss_objective"] + values["loss_entropy"]
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optim.step()
                optim.zero_grad()
                for k in totals:
                    totals[k] += float(values[k].detach())
                n_updates += 1
        if schedule is not None:
            schedule.step()
        collector.update_policy_weights_()
        loss_after = _probe_loss(loss, probe)
        train_seconds = time.perf_counter() - t0
        row = {"iteration": it + 1, "frames": (it + 1) * frames, "productivity": productivity,
               "steady_productivity": steady.mean().item() * n_decisions,
               **{k: v / n_updates for k, v in totals.items()}, "lr": lr,
               "loss_before": loss_before, "loss_after": loss_after,
               "collect_fps": frames / collect_seconds, "train_fps": frames * args.epochs
               / train_seconds, "seconds": collect_seconds + train_seconds}
        if args.eval_every and ((it + 1) % args.eval_every == 0 or it + 1 == args.total_iters):
            row.update(_evaluation(actor, cfg, args, it + 1), **baseline)
            score = _selection_score(row, args.select_by)
            # an actor of the critic's warm-up is the start, not a candidate of the training
            if it + 1 > args.critic_warmup and (best is None or score > best["score"]):
                best = {"iteration": it + 1, "score": score,
                        "actor": copy.deepcopy(actor.state_dict())}
        rows.append(row)
        print(json.dumps(row))
        if logger is not None:
            for k, v in row.items():
                if k not in ("iteration", "frames") and v == v:
                    logger.log_scalar(k, v, step=row["frames"])
        done = it + 1 == args.total_iters
        if (it + 1) % args.checkpoint_every == 0 or done:
            _save(ckpt_path, {"loss": loss.state_dict(), "optim": optim.state_dict(),
                              **({"schedule": schedule.state_dict()} if schedule else {}),
                              "env_rng": env._generator.get_state(),
                              "torch_rng": torch.get_rng_state(), "iteration": it + 1,
                              "log": rows, "best": best, "args": dataclasses.asdict(args),
                              "machine": machine()})
            write_atomic(out / "log.csv", _csv(rows))
        if done:
            break
        t_collect = time.perf_counter()
    collector.shutdown()
    chosen = rows[-1]["iteration"]
    state = actor.state_dict()
    if args.select == "best" and best is not None:
        chosen, state = best["iteration"], best["actor"]
    for row in rows:
        row["selected"] = int(row["iteration"] == chosen)
    write_atomic(out / "log.csv", _csv(rows))
    _save(out / "policy.pt", {"actor": state, "args": dataclasses.asdict(args),
                              "config": dataclasses.asdict(cfg), "iteration": chosen,
                              "machine": machine()})
    return rows


def _standardise_per_swarm(advantage: torch.Tensor) -> torch.Tensor:
    """Advantages (swarms, decisions, robots, 1) standardised within each swarm."""
    dims = tuple(range(1, advantage.dim()))
    mean = advantage.mean(dim=dims, keepdim=True)
    std = advantage.std(dim=dims, keepdim=True)
    return (advantage - mean) / std.clamp_min(1e-8)


def _csv(rows: list[dict]) -> str:
    """Rows with differing keys (evaluation ones come every few iterations) as one table."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in rows for k in r)),
                            restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _tensorboard(out: Path):
    from torchrl.record.loggers import TensorboardLogger

    return TensorboardLogger(exp_name="tb", log_dir=str(out))


def _evaluation(actor, cfg, args: Args, iteration: int) -> dict:
    """Steady-state productivity of the current (stochastic) actor on full-length episodes
    of the target config, through the same harness as every baseline; its own seed per
    iteration so that it draws nothing from the training's generators. With
    ``--select-runs`` the actor is scored again for the selection, on that many runs of
    one seed shared by every iteration (``select_`` columns)."""
    from .policy import ActorPolicy

    policy = ActorPolicy(actor, cfg.N, name="learned", decision_steps=decision_steps(args, cfg.dt),
                         obs_fields=cfg.obs_fields)
    row = _score(policy, cfg, args, args.eval_runs, 10_000 + iteration, "eval")
    if args.select_runs:
        row.update(_score(policy, cfg, args, args.select_runs, SELECT_SEED, "select"))
    return row


# the seed of every iteration's --select-runs scoring: one for all, apart from the periodic
# evaluations' 10_000 + iteration and from the seeds the results evaluate on (7 and 101)
SELECT_SEED = 20_000


def _score(policy, cfg, args: Args, runs: int, seed: int, prefix: str) -> dict:
    """``<prefix>_steady`` and ``_ci95`` on the config; with ``--eval-r-int`` also the
    fraction of the analytic optimum at each of those r_int and their mean, ``_score``."""
    s = evaluate(policy, cfg, runs, seed=seed).steady_summary
    row = {f"{prefix}_steady": s.mean, f"{prefix}_ci95": s.ci95}
    if args.eval_r_int:
        from sacrifice_env.analytic import analytic_optimum

        fractions = {}
        for r_int in args.eval_r_int:
            point = cfg.replace(r_int=r_int)
            steady = evaluate(policy, point, runs, seed=seed)
            optimum = analytic_optimum(point.N, point.r_L, r_int, point.tau_p).productivity
            fractions[f"{prefix}_rint{r_int:g}"] = steady.steady_summary.mean / float(optimum)
        row.update(fractions, **{f"{prefix}_score": sum(fractions.values()) / len(fractions),
                                 f"{prefix}_worst": min(fractions.values())})
    return row


def _selection_score(row: dict, by: str = "mean") -> float:
    """What --select best compares: the --select-runs score where there is one, else the
    periodic evaluation's (over --eval-r-int the mean fraction, or with ``by`` "worst" the
    lowest; else the steady state)."""
    score = "worst" if by == "worst" else "score"
    for prefix in ("select", "eval"):
        for key in (f"{prefix}_{score}", f"{prefix}_steady"):
            if key in row:
                return row[key]
    raise KeyError("no evaluation in this row")


def _baseline_row(cfg, args: Args) -> dict:
    """The adaptive rule's simulated steady state and the analytic optimum, for reference."""
    from baselines.adaptive import PAPER_ALPHA, AdaptiveSwitching
    from sacrifice_env.analytic import analytic_optimum

    alpha = PAPER_ALPHA.get(cfg.preset, 0.01 if cfg.spatial else 1.0)
    if cfg.spatial:
        # paper section 6: the rule reads the effective rate; no mean-field optimum applies
        rule = AdaptiveSwitching(alpha=alpha, rate="effective", warmup="pl")
        optimum = math.nan
    else:
        rule = AdaptiveSwitching(alpha=alpha)
        optimum = float(analytic_optimum(cfg.N, cfg.r_L, cfg.r_int, cfg.tau_p).productivity)
    adaptive = evaluate(rule, cfg, args.eval_runs, seed=10_000)
    return {"adaptive_steady": adaptive.steady_summary.mean, "optimum": optimum}


# what may change between a run and its resumption: how far to go, how to checkpoint and
# log, and how often to evaluate (evaluation draws from its own generator only)
_RESUMABLE_CHANGES = {"total_iters", "checkpoint_every", "resume", "out", "tensorboard",
                      "eval_every", "eval_runs", "select"}


def _check_resumable(saved: dict, args: Args) -> None:
    old = saved_args(saved, Path(args.out) / "checkpoint.pt")
    changed = {k: (getattr(old, k), getattr(args, k)) for k in saved
               if k not in _RESUMABLE_CHANGES and getattr(args, k) != getattr(old, k)}
    # a linear schedule is laid out over total_iters: more iterations would be a new schedule
    if args.lr_schedule == "linear" and old.total_iters != args.total_iters:
        changed["total_iters"] = (old.total_iters, args.total_iters)
    if changed:
        detail = ", ".join(f"{k}: {old!r} -> {new!r}" for k, (old, new) in changed.items())
        raise ValueError(f"--resume with arguments that differ from the checkpoint's ({detail})")


def _probe_loss(loss: ClipPPOLoss, sample) -> float:
    """The PPO loss on ``sample`` (frames of the batch, a tensordict), without updating
    anything: the training loop should lower it on the batch it trains on."""
    with torch.no_grad():
        values = loss(sample)
    return float(values["loss_objective"] + values["loss_critic"] + values["loss_entropy"])


def main(argv=None, prog: str = "python -m train.mappo") -> int:
    args = parse_args(argv, prog)
    try:
        train(args)
    except files.FileFormatError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
