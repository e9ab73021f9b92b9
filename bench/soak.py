"""Soak run: a million steps of the batched core and 10^5 of the PettingZoo env.

    .venv/bin/python bench/soak.py [--core-steps 1000000] [--env-steps 100000] [--B 16]

Random actions (each robot asks to switch with p=0.05 per step), swarms reset when
their episode ends and, besides, a random eighth of them every 500 steps. Every step
checks that observations and rewards are finite; every checkpoint (20 in a run) checks
the state's invariants and the process's resident memory. After the first checkpoint
(the warm-up) the resident memory must stay within 5% of its value there. Exits 1 and
says what failed on any violation; prints the figures either way.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sacrifice_env import AgentState, Simulator, make_config, sacrifice_v0  # noqa: E402
from sacrifice_env.core import PL, PL_DAGGER  # noqa: E402

SWITCH_PROB = 0.05
CHECKPOINTS = 20
MEMORY_TOLERANCE = 0.05


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class Failure(AssertionError):
    pass


def check(condition: bool, what: str) -> None:
    if not condition:
        raise Failure(what)


def check_state(sim: Simulator, state, cfg) -> None:
    """The invariants of a SwarmState that hold after every step."""
    check(bool(((state.t >= 0) & (state.t <= cfg.n_steps)).all()), "t out of [0, n_steps]")
    check(bool(((state.mode >= 0) & (state.mode <= PL)).all()), "mode out of range")
    check(bool(torch.isfinite(state.err).all() and (state.err >= 0).all()), "error not finite or < 0")
    check(bool((state.err[state.mode == PL] == 0).all()), "a PL with a nonzero error")
    dagger = state.mode == PL_DAGGER
    check(bool((state.pd_elapsed[~dagger] == 0).all()), "PL_dagger time outside PL_dagger")
    check(bool((state.pd_elapsed[dagger] < state.pd_needed[dagger]).all()),
          "a PL_dagger past its penalty")
    check(bool(torch.equal(state.window.to(torch.int32).sum(dim=1), state.window_sum)),
          "window sums differ from the window's counts")
    check(bool((state.window_sum[:, 1] <= state.window_sum[:, 0]).all()),
          "more effective interactions than interactions")
    check(bool((state.productive.to(torch.int64) <= state.t.view(-1, 1)).all()),
          "more productive steps than steps")
    gamma = sim.gamma(state)
    check(bool(((gamma >= 0) & (gamma < 1)).all()), "gamma out of [0, 1)")
    codes = sim.agent_state(state)
    counts = torch.stack([(codes == s).sum(dim=1) for s in AgentState], dim=1)
    check(bool((counts.sum(dim=1) == cfg.N).all()), "agent states do not add up to N")


def soak_core(steps: int, B: int) -> dict:
    cfg = make_config("paper_abm", initial_pl=5)
    sim = Simulator(cfg)
    gen = torch.Generator().manual_seed(0)
    act = torch.Generator().manual_seed(1)
    state = sim.init(B)
    every = max(1, steps // CHECKPOINTS)
    memory, resets, start = [], 0, time.perf_counter()
    with torch.inference_mode():
        for k in range(1, steps + 1):
            switch = torch.rand((B, cfg.N), generator=act) < SWITCH_PROB
            result = sim.step(state, switch, gen)
            obs = sim.observe(state, result.code)
            check(bool(torch.isfinite(obs).all()), f"core: non-finite observation at step {k}")
            check(bool(torch.isfinite(result.reward).all()), f"core: non-finite reward at step {k}")
            mask = result.truncated.clone()
            if k % 500 == 0:
                mask |= torch.rand(B, generator=act) < 0.125
            if mask.any():
                sim.reset(state, mask)
                resets += int(mask.sum())
            if k % every == 0:
                check_state(sim, state, cfg)
                memory.append(rss_bytes())
    seconds = time.perf_counter() - start
    return {"steps": steps, "B": B, "resets": resets, "seconds": seconds,
            "agent_steps_per_s": steps * B * cfg.N / seconds, "memory": memory}


def soak_env(steps: int) -> dict:
    env = sacrifice_v0.parallel_env(preset="paper_abm", initial_pl=5)
    rng = np.random.default_rng(0)
    every = max(1, steps // CHECKPOINTS)
    obs, _ = env.reset(seed=0)
    memory, episodes, start = [], 1, time.perf_counter()
    space = env.observation_space(env.possible_agents[0])
    for k in range(1, steps + 1):
        if not env.agents or k % 2000 == 0:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            episodes += 1
        actions = {a: int(rng.random() < SWITCH_PROB) for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        values = np.stack(list(obs.values())) if obs else np.zeros((0, 1))
        check(bool(np.isfinite(values).all()), f"env: non-finite observation at step {k}")
        check(all(np.isfinite(r) for r in rewards.values()), f"env: non-finite reward at step {k}")
        if k % every == 0:
            check(all(space.contains(o) for o in obs.values()), f"env: observation outside its space at {k}")
            check(not any(terms.values()), "env: a robot terminated (the env only truncates)")
            memory.append(rss_bytes())
    seconds = time.perf_counter() - start
    return {"steps": steps, "episodes": episodes, "seconds": seconds,
            "env_steps_per_s": steps / seconds, "memory": memory}


def memory_drift(memory: list[int]) -> float:
    """Largest relative departure of resident memory from its value after warm-up."""
    base = memory[0]
    return max(abs(m - base) / base for m in memory[1:]) if len(memory) > 1 else 0.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--core-steps", type=int, default=10**6)
    parser.add_argument("--env-steps", type=int, default=10**5)
    parser.add_argument("--B", type=int, default=16, help="swarms in the batched core")
    args = parser.parse_args()
    for flag, value, low in (("--core-steps", args.core_steps, CHECKPOINTS),
                             ("--env-steps", args.env_steps, CHECKPOINTS), ("--B", args.B, 1)):
        if value < low:
            parser.error(f"{flag} must be >= {low}")
    failed = False
    for label, run in (("batched core", lambda: soak_core(args.core_steps, args.B)),
                       ("PettingZoo env", lambda: soak_env(args.env_steps))):
        try:
            out = run()
        except Failure as err:
            print(f"{label}: FAILED: {err}")
            failed = True
            continue
        drift = memory_drift(out["memory"])
        mib = [m / 2**20 for m in out["memory"]]
        rate = {k: v for k, v in out.items() if k.endswith("_per_s")}
        print(f"{label}: {out['steps']:,} steps in {out['seconds']:.0f} s "
              + ", ".join(f"{k} {v:,.0f}" for k, v in rate.items())
              + f"; resident memory {mib[0]:.1f} MiB after warm-up, {min(mib):.1f}-{max(mib):.1f} "
              f"MiB over {len(mib)} checkpoints, drift {drift:.2%} (limit {MEMORY_TOLERANCE:.0%})")
        print(f"{label}: resident MiB per checkpoint: " + " ".join(f"{m:.1f}" for m in mib))
        if drift > MEMORY_TOLERANCE:
            print(f"{label}: FAILED: resident memory drifted {drift:.2%}")
            failed = True
    print("soak: FAILED" if failed else "soak: passed (no NaN or inf, invariants held, memory flat)")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
