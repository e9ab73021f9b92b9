"""Our env side by side with the environments a user would pick instead, in one process.

    bash setup.sh && .venv/bin/pip install -c constraints.txt -e ".[bench]"
    .venv/bin/python bench/peers.py [--repeats 5] [--quick] [--markdown results/performance.md]

Three comparisons, each a median of ``--repeats`` timed runs after one warm-up run, with
the actions precomputed so that the env (or the training step) is what is timed:

1. PettingZoo parallel API: ``sacrifice_v0`` (``paper_abm``, N = 3, 10, 30) against MPE2's
   ``simple_spread_v4`` (N = 3, 10, discrete actions; MPE2 1.2 renumbered v3 as v4);
2. batched on the CPU: our core's step + observation (N = 4, 30) against VMAS
   ``dispersion`` (N = 4, 30) at B = 1, 1024, 8192;
3. training: frames/s of collection and of the PPO update of one MAPPO iteration, our
   TorchRL env against VMAS ``navigation`` through TorchRL's ``VmasEnv``, with the same
   networks (two hidden layers of 64, shared actor, centralised critic), the same
   number of parallel envs and the same frames per batch.

Prints the machine, thread count and package versions, then the table with the ratio
ours / peer; ``--markdown PATH`` writes the same text to PATH (atomically).
"""

from __future__ import annotations

import argparse
import io
import os
import platform
import statistics
import sys
import time
from contextlib import redirect_stdout
from importlib.metadata import version
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sacrifice_env import Simulator, make_config, sacrifice_v0  # noqa: E402
from sacrifice_env.outputs import write_atomic  # noqa: E402

SWITCH_PROB = 0.02  # our random actions: each robot asks to switch with this probability


def _median(fn, repeats: int) -> float:
    """Median of ``repeats`` calls of ``fn`` (each returns a rate), after one warm-up call."""
    fn()
    return statistics.median(fn() for _ in range(repeats))


# --- 1. PettingZoo parallel API ------------------------------------------------------------
def _parallel_rate(env, plan: list[dict], seed: int = 0) -> float:
    env.reset(seed=seed)
    start = time.perf_counter()
    for actions in plan:
        if not env.agents:
            env.reset(seed=seed)
        env.step(actions)
    return len(plan) / (time.perf_counter() - start)


def pettingzoo_ours(N: int, steps: int, repeats: int) -> float:
    env = sacrifice_v0.parallel_env(preset="paper_abm", N=N, initial_pl=max(1, N // 6))
    rng = np.random.default_rng(0)
    agents = env.possible_agents
    plan = [dict(zip(agents, (rng.random(N) < SWITCH_PROB).astype(int).tolist()))
            for _ in range(steps)]
    return _median(lambda: _parallel_rate(env, plan), repeats)


def pettingzoo_mpe(N: int, steps: int, repeats: int) -> float:
    from mpe2 import simple_spread_v4

    env = simple_spread_v4.parallel_env(N=N, max_cycles=10**6, continuous_actions=False)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    agents = env.possible_agents
    plan = [dict(zip(agents, rng.integers(0, 5, N).tolist())) for _ in range(steps)]
    return _median(lambda: _parallel_rate(env, plan), repeats)


# --- 2. batched ----------------------------------------------------------------------------
def batched_ours(N: int, B: int, steps: int, repeats: int) -> float:
    cfg = make_config("paper_abm", N=N, initial_pl=max(1, N // 6))
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(0)
    act = torch.Generator().manual_seed(1)
    plan = [torch.rand((B, N), generator=act) < SWITCH_PROB for _ in range(min(steps, 32))]

    def run() -> float:
        with torch.inference_mode():
            state = sim.init(B)
            start = time.perf_counter()
            for k in range(steps):
                sim.step(state, plan[k % len(plan)], gen)
                sim.observe(state)
            return B * N * steps / (time.perf_counter() - start)

    return _median(run, repeats)


def batched_vmas(N: int, B: int, steps: int, repeats: int) -> float:
    import vmas

    env = vmas.make_env("dispersion", num_envs=B, device="cpu", continuous_actions=True,
                        n_agents=N, seed=0)
    gen = torch.Generator().manual_seed(1)
    plan = [[torch.rand((B, 2), generator=gen) * 2 - 1 for _ in range(N)]
            for _ in range(min(steps, 32))]

    def run() -> float:
        env.reset()
        start = time.perf_counter()
        for k in range(steps):
            env.step(plan[k % len(plan)])
        return B * N * steps / (time.perf_counter() - start)

    return _median(run, repeats)


# --- 3. a MAPPO iteration ------------------------------------------------------------------
def mappo_fps(env, continuous: bool, frames: int, repeats: int, epochs: int = 4,
              minibatch: int = 4096) -> tuple[float, float]:
    """Median frames/s of collection and of the PPO update (frames x epochs / s) of MAPPO
    on ``env`` (a TorchRL env with one group ``"agents"``), built from TorchRL's parts."""
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(0)
    obs_spec = env.observation_spec["agents", "observation"]
    N, obs_dim = obs_spec.shape[-2], obs_spec.shape[-1]
    act_spec = env.full_action_spec["agents", "action"]
    outputs = 2 * act_spec.shape[-1] if continuous else int(act_spec.space.n)
    net = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=outputs, n_agents=N,
                        centralised=False, share_params=True, depth=2, num_cells=64,
                        activation_class=nn.Tanh)
    if continuous:
        module = TensorDictModule(nn.Sequential(net, NormalParamExtractor()),
                                  in_keys=[("agents", "observation")],
                                  out_keys=[("agents", "loc"), ("agents", "scale")])
        actor = ProbabilisticActor(module, in_keys=[("agents", "loc"), ("agents", "scale")],
                                   out_keys=[("agents", "action")], distribution_class=TanhNormal,
                                   distribution_kwargs={"low": act_spec.space.low,
                                                        "high": act_spec.space.high},
                                   spec=env.full_action_spec["agents", "action"],
                                   return_log_prob=True, log_prob_key=("agents", "action_log_prob"))
    else:
        module = TensorDictModule(net, in_keys=[("agents", "observation")],
                                  out_keys=[("agents", "logits")])
        actor = ProbabilisticActor(module, in_keys=[("agents", "logits")],
                                   out_keys=[("agents", "action")],
                                   distribution_class=torch.distributions.Categorical,
                                   return_log_prob=True, log_prob_key=("agents", "action_log_prob"))
    critic = TensorDictModule(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=N, centralised=True,
                      share_params=True, depth=2, num_cells=64, activation_class=nn.Tanh),
        in_keys=[("agents", "observation")], out_keys=[("agents", "state_value")])
    actor, critic = actor.to(env.device), critic.to(env.device)  # networks where the env is
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2,
                       entropy_coeff=0.001, normalize_advantage=True)
    loss.set_keys(reward=("agents", "reward"), action=("agents", "action"),
                  sample_log_prob=("agents", "action_log_prob"), value=("agents", "state_value"),
                  done=("agents", "done"), terminated=("agents", "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(env, actor, frames_per_batch=frames, total_frames=frames * (repeats + 1),
                          auto_register_policy_transforms=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(),
                          batch_size=min(minibatch, frames))
    collect, update = [], []
    t0 = time.perf_counter()
    for batch in collector:
        t1 = time.perf_counter()
        for key in ("done", "terminated"):  # VMAS keeps these at the root only
            if ("next", "agents", key) not in batch.keys(True):
                flag = batch["next", key]
                batch["next", "agents", key] = flag.unsqueeze(-1).expand(*flag.shape[:-1], N, 1)
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        buffer.empty()
        buffer.extend(batch.reshape(-1))
        for _ in range(epochs):
            for _ in range(max(1, frames // buffer.batch_size)):
                values = loss(buffer.sample())
                (values["loss_objective"] + values["loss_critic"] + values["loss_entropy"]).backward()
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()
        t2 = time.perf_counter()
        collect.append(frames / (t1 - t0))
        update.append(frames * epochs / (t2 - t1))
        t0 = time.perf_counter()
    collector.shutdown()
    # the first iteration warms up
    return statistics.median(collect[1:]), statistics.median(update[1:])


def training_ours(N: int, envs: int, frames: int, repeats: int) -> tuple[float, float]:
    from sacrifice_env.torchrl_env import SacrificeEnv

    env = SacrificeEnv(batch_size=envs, preset="paper_abm", N=N, initial_pl=max(1, N // 6))
    env.set_seed(0)
    return mappo_fps(env, continuous=False, frames=frames, repeats=repeats)


def training_vmas(N: int, envs: int, frames: int, repeats: int) -> tuple[float, float]:
    from torchrl.envs.libs.vmas import VmasEnv

    env = VmasEnv(scenario="navigation", num_envs=envs, continuous_actions=True,
                  max_steps=100, device="cpu", n_agents=N, seed=0)
    return mappo_fps(env, continuous=True, frames=frames, repeats=repeats)


# --- the table -----------------------------------------------------------------------------
SECTIONS = ("pettingzoo", "batched", "training")


def run(repeats: int, quick: bool, only: tuple[str, ...] = SECTIONS, batched_n=(4, 30)) -> None:
    s = 0.25 if quick else 1.0
    versions = ", ".join(f"{p} {version(p)}" for p in
                         ("torch", "torchrl", "tensordict", "pettingzoo", "numpy", "mpe2", "vmas"))
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch threads "
          f"{torch.get_num_threads()}, Python {platform.python_version()}")
    print(f"packages: {versions}")
    print(f"timing: median of {repeats} runs after one warm-up run; our actions switch with "
          f"p={SWITCH_PROB} per robot and step, on paper_abm with N//6 initial PLs")
    print()
    print("| comparison | N | B | ours env-steps/s | ours agent-steps/s | peer | peer env-steps/s "
          "| peer agent-steps/s | ours / peer (agent-steps) |")
    print("|---|---|---|---|---|---|---|---|---|")

    def line(what, N, B, ours, peer_name, peer):
        if peer is None:
            peer_cells, ratio = ["", ""], ""
        else:
            peer_cells, ratio = [f"{peer:,.0f}", f"{peer * N:,.0f}"], f"{ours / peer:.1f}"
        print(f"| {what} | {N} | {B} | {ours:,.0f} | {ours * N:,.0f} | {peer_name} | "
              + " | ".join(peer_cells) + f" | {ratio} |", flush=True)

    for N in (3, 10, 30) if "pettingzoo" in only else ():
        ours = pettingzoo_ours(N, int(4000 * s), repeats)
        peer = pettingzoo_mpe(N, int(4000 * s), repeats) if N in (3, 10) else None
        line("PettingZoo parallel", N, 1, ours, "MPE2 simple_spread_v4" if peer else "", peer)
    for N in batched_n if "batched" in only else ():
        for B in (1, 1024, 8192):
            steps = max(10, int({1: 2000, 1024: 200, 8192: 40}[B] * s))
            ours = batched_ours(N, B, steps, repeats) / (B * N)
            peer = batched_vmas(N, B, steps, repeats) / (B * N)
            line("batched core (CPU)", N, B, ours * B, "VMAS dispersion", peer * B)
    if "training" not in only:
        return
    print()
    envs, frames = 32, int(32 * 250 * s)
    print(f"MAPPO iteration: {envs} parallel envs, {frames} frames per batch, 4 epochs, "
          f"minibatch 4096, networks 2 x 64 (shared actor, centralised critic)")
    print()
    print("| env | N | collection frames/s | agent-frames/s | update frames/s (x epochs) "
          "| collection ours / VMAS |")
    print("|---|---|---|---|---|---|")
    vmas_collect = {}
    for N in (4,):
        c, u = training_vmas(N, envs, frames, repeats)
        vmas_collect[N] = c
        print(f"| VMAS navigation | {N} | {c:,.0f} | {c * N:,.0f} | {u:,.0f} | |", flush=True)
    for N in (4, 30):
        c, u = training_ours(N, envs, frames, repeats)
        ratio = f"{c / vmas_collect[N]:.2f}" if N in vmas_collect else ""
        print(f"| ours (paper_abm) | {N} | {c:,.0f} | {c * N:,.0f} | {u:,.0f} | {ratio} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per figure (median)")
    parser.add_argument("--quick", action="store_true", help="a quarter of the steps")
    parser.add_argument("--markdown", type=Path, help="also write the output to this file")
    parser.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS),
                        help="run only these comparisons")
    parser.add_argument("--batched-n", type=int, nargs="+", default=[4, 30],
                        help="robot counts of the batched comparison")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if args.markdown is None:
        run(args.repeats, args.quick, tuple(args.only), tuple(args.batched_n))
        return
    buf = io.StringIO()

    class Tee(io.TextIOBase):
        def write(self, text):
            sys.__stdout__.write(text)
            return buf.write(text)

        def flush(self):
            sys.__stdout__.flush()

    with redirect_stdout(Tee()):
        run(args.repeats, args.quick, tuple(args.only), tuple(args.batched_n))
    command = "python bench/peers.py " + " ".join(sys.argv[1:])
    write_atomic(args.markdown,
                 f"# Performance side by side\n\nMade by `{command}`.\n\n" + buf.getvalue())


if __name__ == "__main__":
    main()
