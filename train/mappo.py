"""MAPPO (centralised critic) and IPPO (``--no-mappo``) on the sacrifice env, from TorchRL's parts.

    .venv/bin/python -m train.mappo --preset meanfield --set r_int=1.0 --total-iters 50

One shared-parameter actor for every robot (``MultiAgentMLP``, decentralised), a critic
that sees every robot's observation (MAPPO) or only its own (IPPO), TorchRL's ``Collector``,
GAE and ``ClipPPOLoss``. Each iteration collects whole episodes (the collector resets every
iteration), so a checkpoint at an iteration boundary holds everything a resumed run needs:
networks, optimiser, the env's and torch's generator states. Checkpoints and the CSV log
are written atomically; ``--resume`` continues from the last checkpoint and, on CPU, gives
the same numbers as a run that was never interrupted.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from sacrifice_env import OBS_DIM, OBS_FIELDS, PRESETS, make_config
from sacrifice_env.outputs import write_atomic
from sacrifice_env.torchrl_env import SacrificeEnv


@dataclass
class Args:
    preset: str = "meanfield"
    """config preset of the training env"""
    set: list[str] = field(default_factory=list)
    """config overrides FIELD=VALUE (repeatable)"""
    mappo: bool = True
    """centralised critic (MAPPO); --no-mappo gives IPPO"""
    seed: int = 0
    """seed of the env, the networks and the sampling"""
    num_envs: int = 16
    """swarms simulated in parallel (the env's batch)"""
    total_iters: int = 20
    """training iterations, each one episode of every swarm"""
    epochs: int = 4
    """PPO epochs over each batch"""
    minibatch: int = 4096
    """frames (swarm-steps) per minibatch"""
    lr: float = 3e-4
    """Adam learning rate"""
    gamma: float = 0.995
    """discount per step"""
    lmbda: float = 0.95
    """GAE lambda"""
    clip: float = 0.2
    """PPO clip epsilon"""
    entropy: float = 0.01
    """entropy bonus coefficient"""
    hidden: int = 64
    """units in each of the two hidden layers"""
    checkpoint_every: int = 5
    """write a checkpoint every this many iterations (and at the end)"""
    out: str = "runs/mappo"
    """folder for checkpoints, the CSV log and the trained policy"""
    resume: bool = False
    """continue from out/checkpoint.pt"""


RATE_COLUMNS = [OBS_FIELDS.index("rate_all"), OBS_FIELDS.index("rate_effective")]


class ObsScale(nn.Module):
    """log1p on the windowed rates, which span orders of magnitude; the rest is in [0, 1]."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = obs.clone()
        out[..., RATE_COLUMNS] = torch.log1p(obs[..., RATE_COLUMNS])
        return out


def build_modules(N: int, args: Args):
    torch.manual_seed(args.seed)
    actor_net = nn.Sequential(ObsScale(), MultiAgentMLP(
        n_agent_inputs=OBS_DIM, n_agent_outputs=2, n_agents=N, centralised=False,
        share_params=True, depth=2, num_cells=args.hidden, activation_class=nn.Tanh))
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[("agents", "observation")],
                         out_keys=[("agents", "logits")]),
        in_keys=[("agents", "logits")], out_keys=[("agents", "action")],
        distribution_class=torch.distributions.Categorical, return_log_prob=True,
        log_prob_key=("agents", "action_log_prob"))
    critic_net = nn.Sequential(ObsScale(), MultiAgentMLP(
        n_agent_inputs=OBS_DIM, n_agent_outputs=1, n_agents=N, centralised=args.mappo,
        share_params=True, depth=2, num_cells=args.hidden, activation_class=nn.Tanh))
    critic = TensorDictModule(critic_net, in_keys=[("agents", "observation")],
                              out_keys=[("agents", "state_value")])
    return actor, critic


def parse_args(argv=None, prog: str = "python -m train.mappo") -> Args:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                                help=f"{Args.__doc_fields__[f.name]} (default {f.default})")
        elif f.name == "preset":
            parser.add_argument(flag, choices=sorted(PRESETS), default=f.default,
                                help=f"{Args.__doc_fields__[f.name]} (default {f.default})")
        elif f.name == "set":
            parser.add_argument(flag, action="append", default=[], metavar="FIELD=VALUE",
                                help=Args.__doc_fields__[f.name])
        else:
            cast = {"int": int, "float": float, "str": str}[f.type]
            parser.add_argument(flag, type=cast, default=f.default,
                                help=f"{Args.__doc_fields__[f.name]} (default {f.default})")
    args = Args(**vars(parser.parse_args(argv)))
    for name in ("num_envs", "total_iters", "epochs", "minibatch", "hidden", "checkpoint_every"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    for name, low, high in (("gamma", 0, 1), ("lmbda", 0, 1), ("clip", 0, 1)):
        if not low < getattr(args, name) <= high:
            parser.error(f"--{name} must be in ({low}, {high}]")
    if not (args.lr > 0 and args.entropy >= 0):
        parser.error("--lr must be > 0 and --entropy >= 0")
    try:
        make_config(args.preset, **_overrides(args.set))
    except ValueError as err:
        parser.error(str(err))
    return args


def _field_docs() -> dict[str, str]:
    """The string literal under each Args field, for --help."""
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(Args))
    docs, body = {}, tree.body[0].body
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr):
            docs[node.target.id] = nxt.value.value
    return docs


Args.__doc_fields__ = _field_docs()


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
    """Run (or resume) training; returns the log rows of this run's iterations."""
    out = Path(args.out)
    cfg = make_config(args.preset, **_overrides(args.set))
    env = SacrificeEnv(batch_size=args.num_envs, config=cfg)
    actor, critic = build_modules(cfg.N, args)
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=args.clip,
                       entropy_coeff=args.entropy, normalize_advantage=False)
    # no advantage normalisation across agents: the team reward is shared
    loss.set_keys(reward=("agents", "reward"), action=("agents", "action"),
                  sample_log_prob=("agents", "action_log_prob"),
                  value=("agents", "state_value"), done=("agents", "done"),
                  terminated=("agents", "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)

    start_iter, rows = 0, []
    ckpt_path = out / "checkpoint.pt"
    ckpt = None
    if args.resume:
        if not ckpt_path.exists():
            raise FileNotFoundError(f"--resume: no checkpoint at {ckpt_path}")
        ckpt = torch.load(ckpt_path, weights_only=False)
        _check_resumable(ckpt["args"], args)
        loss.load_state_dict(ckpt["loss"])
        optim.load_state_dict(ckpt["optim"])
        start_iter, rows = ckpt["iteration"], ckpt["log"]
    if start_iter >= args.total_iters:
        return rows

    frames = args.num_envs * cfg.n_steps
    env.set_seed(args.seed)
    collector = Collector(env, actor, frames_per_batch=frames,
                          total_frames=frames * (args.total_iters - start_iter),
                          reset_at_each_iter=True, auto_register_policy_transforms=False)
    # generator states last, so that nothing done while building the collector shifts them
    if ckpt is not None:
        env._generator.set_state(ckpt["env_rng"])
        torch.set_rng_state(ckpt["torch_rng"])
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(),
                          batch_size=min(args.minibatch, frames))
    out.mkdir(parents=True, exist_ok=True)
    for it, batch in enumerate(collector, start=start_iter):
        t0 = time.perf_counter()
        # the team reward per step is dt/T times the not-lost fraction; scaled by the
        # steps per episode it is the fraction itself, of order one
        batch["next", "agents", "reward"] = batch["next", "agents", "reward"] * cfg.n_steps
        productivity = batch["next", "agents", "reward"].mean().item()
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        buffer.empty()
        buffer.extend(batch.reshape(-1))
        loss_before = _batch_loss(loss, buffer)
        totals = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0, "entropy": 0.0}
        n_updates = 0
        for _ in range(args.epochs):
            for _ in range(max(1, frames // buffer.batch_size)):
                values = loss(buffer.sample())
                total = values["loss_objective"] + values["loss_critic"] + values["loss_entropy"]
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optim.step()
                optim.zero_grad()
                for k in totals:
                    totals[k] += float(values[k].detach())
                n_updates += 1
        collector.update_policy_weights_()
        row = {"iteration": it + 1, "frames": (it + 1) * frames, "productivity": productivity,
               **{k: v / n_updates for k, v in totals.items()},
               "loss_before": loss_before, "loss_after": _batch_loss(loss, buffer),
               "seconds": time.perf_counter() - t0}
        rows.append(row)
        print(json.dumps(row))
        done = it + 1 == args.total_iters
        if (it + 1) % args.checkpoint_every == 0 or done:
            _save(ckpt_path, {"loss": loss.state_dict(), "optim": optim.state_dict(),
                              "env_rng": env._generator.get_state(),
                              "torch_rng": torch.get_rng_state(), "iteration": it + 1,
                              "log": rows, "args": dataclasses.asdict(args)})
            lines = [",".join(rows[0])] + [",".join(f"{r[k]}" for k in rows[0]) for r in rows]
            write_atomic(out / "log.csv", "\n".join(lines) + "\n")
        if done:
            break
    collector.shutdown()
    _save(out / "policy.pt", {"actor": actor.state_dict(), "args": dataclasses.asdict(args),
                              "config": dataclasses.asdict(cfg)})
    return rows


# what may change between a run and its resumption: how far to go and how to checkpoint
_RESUMABLE_CHANGES = {"total_iters", "checkpoint_every", "resume", "out"}


def _check_resumable(saved: dict, args: Args) -> None:
    changed = {k: (v, getattr(args, k)) for k, v in saved.items()
               if k not in _RESUMABLE_CHANGES and getattr(args, k) != v}
    if changed:
        detail = ", ".join(f"{k}: {old!r} -> {new!r}" for k, (old, new) in changed.items())
        raise ValueError(f"--resume with arguments that differ from the checkpoint's ({detail})")


def _batch_loss(loss: ClipPPOLoss, buffer: ReplayBuffer) -> float:
    """The PPO loss over the whole batch, without updating anything: the training loop
    should lower it on the batch it trains on."""
    with torch.no_grad():
        values = loss(buffer[:])
    return float(values["loss_objective"] + values["loss_critic"] + values["loss_entropy"])


def main(argv=None, prog: str = "python -m train.mappo") -> int:
    train(parse_args(argv, prog))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
