"""The paper's section 6 experiments on the cylinder, replayed on the trajectory datasets.

- **Formation** (section 6.1, preset ``formation3``): three robots copying one trajectory
  5 and 10 mm apart along the axis. Individual switching; collaborative switching from
  [DR, PL, DR]; and the same with communication off from 50 s on.
- **Ten random walkers** (section 6.2, preset ``cylinder10``): 30 runs, each placing every
  robot's trajectory at a random angle about the axis and a random shift along it. Fixed
  modes (everybody a DR for good), individual switching, collaborative switching, and the
  rerun with the most central robot started as a PL.

"Collaborative" is the adaptive rule on the *effective* interaction rate, as in paper
section 6 (:class:`baselines.AdaptiveSwitching` with ``rate="effective"``), its warm-up
holding back only PLs (``warmup="pl"``): every DR's effective rate is 0 until some robot has
become a PL, so a lost DR switches at once rather than wait a whole window. The paper gives
no alpha for section 6; this project uses ``ALPHA = 0.01`` (its Fig. 4 value) and reports
alpha = 0.1 and 1 beside it. The figures are productivity per agent over the whole episode,
as the paper reports them.

"Most central" is this project's reading of the paper's robot 4: in each run, the robot in
line of sight of others for the most robot-steps over the episode (its degree in the
line-of-sight graph, summed over time).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from baselines.adaptive import PAPER_ALPHA
from sacrifice_env import geometry
from sacrifice_env.config import SwarmConfig, make_config
from sacrifice_env.core import AgentState, Simulator
from sacrifice_env.evaluate import Summary, evaluate
from sacrifice_env.outputs import commit, csv_text, read_csv, save_figure, write_atomic

from .learned import SEARCH_SEED, feedback_parameters, feedback_policy

ALPHA = PAPER_ALPHA["cylinder10"]
ALPHAS = (0.01, 0.1, 1.0)
RUNS = 30
SEED = 0
BREAK_AT = 50.0  # s, paper section 6.1

# Paper section 6 figures (productivity per agent).
PAPER = {
    ("formation", "individual"): "0.22",
    ("formation", "collaborative"): "0.63",
    ("walkers", "fixed"): "0.02",
    ("walkers", "individual"): "0.138",
    ("walkers", "collaborative"): "0.278 ± 0.046",
    ("walkers", "collaborative, central robot PL"): "0.38 (one run)",
}


def _adaptive(alpha: float):
    from baselines import AdaptiveSwitching

    return AdaptiveSwitching(alpha=alpha, rate="effective", warmup="pl")


def _row(experiment: str, strategy: str, res, alpha: float | None = None) -> dict:
    s: Summary = res.episode_summary
    return {
        "per_run": res.episode,
        "experiment": experiment, "strategy": strategy,
        "alpha": "" if alpha is None else alpha, "runs": res.runs,
        "mean": s.mean, "std": s.std, "ci95": s.ci95,
        "min": float(np.min(res.episode)), "max": float(np.max(res.episode)),
        "paper": PAPER.get((experiment, strategy), ""), "parameters": "",
    }


def formation_experiment(runs: int = RUNS, seed: int = SEED) -> list[dict]:
    """Section 6.1: individual, collaborative from [DR, PL, DR], and the communication break."""
    from baselines import IndividualSwitching

    cfg = make_config("formation3")
    rows = [_row("formation", "individual",
                 evaluate(IndividualSwitching(), cfg.replace(initial_pl=0), runs, seed))]
    broken = cfg.replace(comm_off=((BREAK_AT, math.inf),))
    for alpha in ALPHAS:
        rows.append(_row("formation", "collaborative", evaluate(_adaptive(alpha), cfg, runs, seed), alpha))
        rows.append(_row("formation", f"collaborative, communication off from {BREAK_AT:g} s",
                         evaluate(_adaptive(alpha), broken, runs, seed), alpha))
    return rows


def central_robot(cfg: SwarmConfig, runs: int, seed: int) -> torch.Tensor:
    """(runs,) the most central robot of each run that :func:`evaluate` with this seed
    makes: the one with the most line-of-sight partners summed over the episode."""
    sim = Simulator(cfg)
    # evaluate() draws the placements first from a generator seeded with its seed
    state = sim.init(runs, torch.Generator().manual_seed(seed))
    degree = torch.zeros((runs, cfg.N))
    for k in range(cfg.n_steps + 1):
        step = torch.full((runs,), k, dtype=torch.int64)
        degree += sim.interaction_model.visible(state, step).sum(dim=2)
    return degree.argmax(dim=1)


# the feedback rule's grid in a quick run (sacrifice reproduce --quick, the tests): 18 sets
QUICK_SEARCH = dict(runs=1, top=2, confirm_runs=2, switch_rates=(0.1, 1.0),
                    counts=(0.0, 4.0, math.inf))


def walkers_experiment(runs: int = RUNS, seed: int = SEED, cache: str | None = None,
                       quick_search: bool = False) -> list[dict]:
    """Section 6.2: the ten walkers over ``runs`` placements, every strategy, and this
    project's feedback rule (beyond the paper), its parameters searched on whole episodes
    with the search's own seeds and kept in ``cache`` (``experiments.learned``); a quick
    search (a small grid, not cached) instead with ``quick_search``."""
    from baselines import FixedModes, IndividualSwitching

    cfg = make_config("cylinder10")
    found = (feedback_policy(cfg, None, **QUICK_SEARCH) if quick_search
             else feedback_policy(cfg, cache))
    p = found.policy
    rows = [
        _row("walkers", "fixed", evaluate(FixedModes(0), cfg, runs, seed)),
        _row("walkers", "individual", evaluate(IndividualSwitching(), cfg, runs, seed)),
        {**_row("walkers", "feedback", evaluate(p, cfg, runs, seed)),
         "parameters": feedback_parameters(p)},
    ]
    central = central_robot(cfg, runs, seed)
    start = torch.zeros((runs, cfg.N), dtype=torch.bool)
    start[torch.arange(runs), central] = True
    for alpha in ALPHAS:
        rows.append(_row("walkers", "collaborative", evaluate(_adaptive(alpha), cfg, runs, seed), alpha))
        res = evaluate(_adaptive(alpha), cfg, runs, seed, initial_pl=start)
        rows.append(_row("walkers", "collaborative, central robot PL", res, alpha))
    return rows


def policy_files(policies: Path) -> list[Path]:
    """The policies trained on cylinder10 in ``policies`` (its ``cylinder10`` folder)."""
    return sorted((Path(policies) / "cylinder10").glob("*.pt"))


def learned_rows(runs: int = RUNS, seed: int = SEED, policies: Path = Path("results/policies")) -> list[dict]:
    """The MAPPO policies trained on cylinder10 (``python -m train.sweep --preset
    cylinder10``), every seed pooled, on the same runs as the baselines."""
    from train.policy import LearnedPolicy

    files = policy_files(policies)
    by_algo: dict[str, list] = {}
    for f in files:
        by_algo.setdefault(f.name.split("_")[0], []).append(f)
    rows = []
    cfg = make_config("cylinder10")
    for algo, paths in sorted(by_algo.items()):
        results = [evaluate(LearnedPolicy(p), cfg, runs, seed) for p in paths]
        pooled = np.concatenate([r.episode for r in results])
        s = Summary.of(pooled)
        rows.append({
            "per_run": pooled,
            "experiment": "walkers", "strategy": f"{algo.upper()} (learned, {len(paths)} seeds)",
            "alpha": "", "runs": len(pooled), "mean": s.mean, "std": s.std, "ci95": s.ci95,
            "min": float(pooled.min()), "max": float(pooled.max()), "paper": "",
            "parameters": "",
        })
    return rows


def readme_section(out: Path) -> list[str]:
    """The paper-vs-project table for section 6, from the CSVs :func:`run` wrote."""
    if not (out / "hardware.csv").exists():
        return []
    rows = read_csv(out / "hardware.csv")
    runs = read_csv(out / "hardware_runs.csv")
    brk = read_csv(out / "hardware_break.csv")

    def get(exp, strategy, alpha=""):
        for r in rows:
            if r["experiment"] == exp and r["strategy"] == strategy and r["alpha"] in (str(alpha), ""):
                return r
        raise KeyError((exp, strategy, alpha))

    def per_run(exp, strategy, alpha):
        return np.array([float(r["productivity"]) for r in runs if r["experiment"] == exp
                         and r["strategy"] == strategy and r["alpha"] == str(alpha)])

    def fmt(r):
        return f"{float(r['mean']):.3f} ± {float(r['ci95']):.3f}"

    def within(value, paper, tol=0.25):
        return abs(value / paper - 1) <= tol

    a = ALPHA
    f_ind, f_col = get("formation", "individual"), get("formation", "collaborative", a)
    w_fix, w_ind = get("walkers", "fixed"), get("walkers", "individual")
    w_col = get("walkers", "collaborative", a)
    w_cen = get("walkers", "collaborative, central robot PL", a)
    col_runs = per_run("walkers", "collaborative", a)
    cen_runs = per_run("walkers", "collaborative, central robot PL", a)
    ind = float(w_ind["mean"])
    hyst = np.array([float(r["hysteresis_s"]) for r in brk])
    before = np.array([int(r["pl_dagger_entries_before_break"]) for r in brk])
    after = np.array([int(r["pl_dagger_entries_after_pl_left"]) for r in brk])
    order = float(w_fix["mean"]) < ind < float(w_col["mean"])
    lines = [
        "## Paper vs project (section 6, the cylinder)",
        "",
        f"`sacrifice hardware` (part of `sacrifice reproduce`): {w_col['runs']} runs per strategy, "
        f"productivity per agent over the whole 200 s episode, mean ± 95% CI over runs. "
        f"\"Collaborative\" is the adaptive rule on the effective rate with alpha = {a:g} "
        "(its warm-up holding back PLs only, `warmup=\"pl\"`); "
        "the paper gives no alpha for section 6 (`hardware.csv` has alpha = 0.1 and 1 too). "
        "The trajectories are synthetic (`sacrifice_env/trajectories.py`): only the IMU "
        "model's error scale was calibrated, on the ten walkers' fixed-mode and "
        "individual-switching numbers, never on a collaborative one.",
        "",
        "| claim | paper | project | verdict |",
        "|---|---|---|---|",
        f"| Formation, individual switching (6.1) | 0.22 | {fmt(f_ind)} | "
        f"{'within ±25%' if within(float(f_ind['mean']), 0.22) else 'off by more than 25%'} "
        "(calibrated: the formation copies the dataset's robot whose individual switching "
        "here is nearest 0.22, `trajectories.FORMATION_ROBOT`) |",
        f"| Formation, collaborative from [DR, PL, DR] (6.1) | 0.63, robot 1 the dedicated PL | "
        f"{fmt(f_col)} | {'within ±25%' if within(float(f_col['mean']), 0.63) else 'off by more than 25%'} |",
        f"| Communication off at 50 s: the PL holds on a while (hysteresis from tau_window = "
        f"40 s), then the robots mode-switch (6.1) | PL held 50-80 s, then switching | PL held "
        f"{np.nanmedian(hyst):.1f} s after the break (median of the {np.isfinite(hyst).sum()} "
        f"of {len(brk)} recorded runs where robot 1 was the PL at the break, range "
        f"{np.nanmin(hyst):.1f}-{np.nanmax(hyst):.1f}); PL_dagger entries: {before.mean():.1f} "
        f"before the break, {after.mean():.1f} after the PL left | "
        f"{'reproduced' if np.nanmedian(hyst) > 0 and after.mean() > before.mean() else 'not reproduced'} |",
        f"| Ten walkers, fixed modes (6.2) | 0.02 | {fmt(w_fix)} | calibrated "
        f"({'within' if within(float(w_fix['mean']), 0.02) else 'outside'} ±25%) |",
        f"| Ten walkers, individual switching (6.2) | 0.138 | {fmt(w_ind)} | calibrated "
        f"({'within' if within(ind, 0.138) else 'outside'} ±25%) |",
        f"| Ten walkers, collaborative switching (6.2) | 0.278 ± 0.046 | {fmt(w_col)} "
        f"(std {float(w_col['std']):.3f}) | "
        f"{'within ±25%' if within(float(w_col['mean']), 0.278) else 'off by more than 25%'} |",
        f"| Ordering fixed < individual < collaborative | yes | {order} | "
        f"{'reproduced' if order else 'not reproduced'} |",
        f"| Collaborative beats individual in every run | all 30 | in {int((col_runs > ind).sum())} "
        f"of {len(col_runs)} | {'reproduced' if (col_runs > ind).all() else 'not reproduced'} |",
        f"| Starting the most central robot as PL raises productivity | 0.38 (one run) | "
        f"{fmt(w_cen)}; higher in {int((cen_runs > col_runs).sum())} of {len(col_runs)} paired runs | "
        f"{'reproduced' if float(w_cen['mean']) > float(w_col['mean']) else 'not reproduced'} |",
    ]
    others = [r for r in rows if r["experiment"] == "walkers" and r["strategy"] == "collaborative"]
    lines.append(
        "| Ten walkers, collaborative, other alphas (not the paper's; for sensitivity) | - | "
        + "; ".join(f"alpha {float(r['alpha']):g}: {fmt(r)}" for r in others) + " | - |")
    feedback = next((r for r in rows if r["experiment"] == "walkers"
                     and r["strategy"] == "feedback"), None)
    if feedback is not None:
        lines.append(
            f"| Ten walkers, the feedback rule (this project's, beyond the paper; parameters "
            f"searched on whole episodes, seeds {SEARCH_SEED}-{SEARCH_SEED + 1}: "
            f"{feedback['parameters']}) | - | "
            f"{fmt(feedback)}: {float(feedback['mean']) / float(w_col['mean']):.3f} of the "
            f"adaptive rule | - |")
    learned = [r for r in rows if "learned" in r["strategy"]]
    for r in learned:
        versus = f"{fmt(r)} vs {fmt(w_col)}: ratio {float(r['mean']) / float(w_col['mean']):.3f}"
        if feedback is not None:
            versus += (f"; vs the feedback rule {fmt(feedback)}: ratio "
                       f"{float(r['mean']) / float(feedback['mean']):.3f}")
        lines.append(f"| {r['strategy']} on cylinder10, against the adaptive rule"
                     f"{' and the feedback rule' if feedback is not None else ''} | - | {versus} | - |")
    logs = sorted((out / "policies" / "cylinder10").glob("*.log.csv"))
    if logs:
        seconds = [sum(float(r["seconds"]) for r in read_csv(f)) for f in logs]
        fps = [float(r["collect_fps"]) for f in logs for r in read_csv(f)]
        lines.append(
            f"| Training cost of the cylinder10 policies | - | {len(logs)} runs of "
            f"{len(read_csv(logs[0]))} iterations, median {np.median(seconds):.0f} s each "
            f"(collection and update), collection median {np.median(fps):,.0f} frames/s | - |")
    lines += [
        "",
        "Figures: `fig6_formation_modes.png` (paper Fig. 6c-e: the robots' modes over time in "
        "the three formation cases) and `fig7_walkers.png` (paper Fig. 7: modes, trajectories "
        "and interaction networks over 0-200 s and 150-195 s of one collaborative run).",
    ]
    return lines


def print_table(rows: list[dict]) -> None:
    print(f"{'experiment':10s} {'strategy':44s} {'alpha':>6s} {'runs':>5s} {'mean':>7s} "
          f"{'± ci95':>7s} {'paper':>16s}")
    for r in rows:
        print(f"{r['experiment']:10s} {r['strategy']:44s} {r['alpha']!s:>6s} {r['runs']:5d} "
              f"{r['mean']:7.3f} {r['ci95']:7.3f} {r['paper']:>16s}")


# --- one recorded episode, for the figures ---------------------------------------------------
@dataclass(frozen=True)
class Episode:
    """One run, step by step: what the figures of paper Figs. 6-7 are drawn from."""

    config: SwarmConfig
    time: np.ndarray  # (n_steps + 1,) s
    code: np.ndarray  # (n_steps + 1, N) AgentState codes
    positions: np.ndarray  # (n_steps + 1, N, 3) sensor positions, m
    events: np.ndarray  # (E, 3) int: step, robot a, robot b of every interaction
    productivity: float  # <Pi/N> of the run


def record(cfg: SwarmConfig, policy, seed: int = SEED, initial_pl: torch.Tensor | None = None) -> Episode:
    """Run one swarm of ``cfg`` under ``policy`` and keep every step (B = 1). Seeds as
    :func:`evaluate`, so the placement is that of run 0 of an evaluation with this seed."""
    from baselines import with_initial_pl

    cfg = with_initial_pl(policy, cfg)
    sim = Simulator(cfg)
    env_gen = torch.Generator().manual_seed(seed)
    state = sim.init(1, env_gen, initial_pl)
    policy.reset(cfg, 1, torch.Generator().manual_seed(seed + 1))
    n = cfg.n_steps
    codes = [sim.agent_state(state)[0]]
    positions = [sim.positions(state)[0]]
    events = []
    with torch.inference_mode():
        for k in range(n):
            draws = sim.draw(state, env_gen)
            result = sim.apply(state, policy.act(sim.observe(state, codes[-1].unsqueeze(0))), draws)
            valid = draws.ev_valid[0]
            for a, b in zip(draws.ev_a[0][valid].tolist(), draws.ev_b[0][valid].tolist()):
                events.append((k + 1, a, b))
            codes.append(result.code[0])
            positions.append(sim.positions(state)[0])
    return Episode(
        config=cfg,
        time=np.arange(n + 1) * cfg.dt,
        code=torch.stack(codes).numpy(),
        positions=torch.stack(positions).numpy(),
        events=np.array(events, dtype=np.int64).reshape(-1, 3),
        productivity=float(sim.productivity(state).mean()),
    )


# --- figures -------------------------------------------------------------------------------------
STATE_COLOURS = {
    AgentState.DR_NotLost: "#2e7d32",  # green: productive
    AgentState.DR_Lost: "#c62828",  # red
    AgentState.PL_dagger: "#f9a825",  # yellow
    AgentState.PL: "#1565c0",  # blue
}


def plot_modes(ax, episode: Episode, title: str) -> None:
    """Robot-mode time series (paper Figs. 6c-e and 7a): one row per robot."""
    from matplotlib.colors import ListedColormap

    cmap = ListedColormap([STATE_COLOURS[s] for s in AgentState])
    t = episode.time
    ax.imshow(episode.code.T, aspect="auto", interpolation="nearest", cmap=cmap, vmin=-0.5,
              vmax=3.5, extent=(t[0], t[-1], episode.config.N - 0.5, -0.5))
    ax.set_yticks(range(episode.config.N))
    ax.set_yticklabels([f"robot {i}" for i in range(episode.config.N)], fontsize=7)
    ax.set_xlabel("time (s)")
    ax.set_title(f"{title}: <Pi/N> = {episode.productivity:.3f}", fontsize=9)


def state_legend(fig) -> None:
    from matplotlib.patches import Patch

    handles = [Patch(color=STATE_COLOURS[s], label=s.name) for s in AgentState]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8, frameon=False)


def plot_network(ax, episode: Episode, start: float, end: float) -> None:
    """Interaction network over [start, end] s (paper Figs. 7b-c): edge width grows with the
    number of interactions; nodes sit at the robots' mean unrolled positions."""
    import networkx as nx

    cfg = episode.config
    steps = episode.events[:, 0] * cfg.dt
    inside = episode.events[(steps >= start) & (steps <= end)]
    graph = nx.Graph()
    graph.add_nodes_from(range(cfg.N))
    for _, a, b in inside:
        w = graph.get_edge_data(a, b, {"weight": 0})["weight"]
        graph.add_edge(int(a), int(b), weight=w + 1)
    window = (episode.time >= start) & (episode.time <= end)
    xy = episode.positions[window]
    # circular mean of the angle, so a robot crossing theta = 0 stays in place
    angle = np.arctan2(xy[..., 1].mean(0), xy[..., 0].mean(0)) % (2 * np.pi)
    radius = cfg.trajectory_data.radius
    pos = {i: (angle[i] * radius, xy[:, i, 2].mean()) for i in range(cfg.N)}
    weights = np.array([d["weight"] for *_, d in graph.edges(data=True)], dtype=float)
    widths = 0.5 + 4.0 * weights / weights.max() if len(weights) else []
    nx.draw_networkx(graph, pos=pos, ax=ax, node_color="#90caf9", node_size=260, font_size=8,
                     width=widths, edge_color="#555555")
    ax.set_title(f"interactions {start:g}-{end:g} s ({len(inside)} in all)", fontsize=9)
    ax.set_xlabel("arc length (m)")
    ax.set_ylabel("height (m)")
    ax.set_xlim(0, 2 * np.pi * radius)
    ax.set_ylim(0, cfg.trajectory_data.height)
    ax.tick_params(labelleft=True, labelbottom=True, left=True, bottom=True)


def plot_trajectories(ax, episode: Episode, robots: list[int] | None = None) -> None:
    """Ground-truth trajectories on the unrolled cylinder (paper Figs. 3b and 7d)."""
    cfg = episode.config
    radius = cfg.trajectory_data.radius
    robots = list(range(cfg.N)) if robots is None else robots
    for i in robots:
        x = geometry.arc_length(episode.positions[:, i], radius)
        z = episode.positions[:, i, 2]
        # break the line where it wraps around the seam
        jump = np.abs(np.diff(x)) > np.pi * radius
        x, z = x.copy(), z.copy()
        x[1:][jump] = np.nan
        ax.plot(x, z, lw=0.8, label=f"robot {i}")
        ax.plot(x[0], z[0], "o", ms=3, color=ax.lines[-1].get_color())
    ax.set_xlim(0, 2 * np.pi * radius)
    ax.set_ylim(0, cfg.trajectory_data.height)
    ax.set_xlabel("arc length (m)")
    ax.set_ylabel("height (m)")
    ax.legend(fontsize=6, ncol=2, loc="upper right")


def figures(out: Path) -> dict[str, float]:
    """The formation and walkers figures; returns the recorded runs' productivities."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from baselines import IndividualSwitching

    form = make_config("formation3")
    eps = [
        ("individual switching", record(form.replace(initial_pl=0), IndividualSwitching())),
        ("collaborative from [DR, PL, DR]", record(form, _adaptive(ALPHA))),
        (f"communication off from {BREAK_AT:g} s",
         record(form.replace(comm_off=((BREAK_AT, math.inf),)), _adaptive(ALPHA))),
    ]
    fig, axes = plt.subplots(3, 1, figsize=(8, 5.5), sharex=True, constrained_layout=True)
    for ax, (title, ep) in zip(axes, eps):
        plot_modes(ax, ep, title)
        if "communication" in title:
            ax.axvline(BREAK_AT, color="k", lw=1, ls="--")
        else:
            ax.set_xlabel("")  # the time axis is shared
    fig.get_layout_engine().set(rect=(0, 0.05, 1, 0.95))
    state_legend(fig)
    fig.suptitle(f"formation3 (paper Fig. 6c-e), alpha = {ALPHA:g}, seed {SEED}", fontsize=10)
    save_figure(fig, out / "fig6_formation_modes.png")
    plt.close(fig)

    walk = make_config("cylinder10")
    ep = record(walk, _adaptive(ALPHA))
    fig = plt.figure(figsize=(11, 7.5), constrained_layout=True)
    grid = fig.add_gridspec(2, 3)
    plot_modes(fig.add_subplot(grid[0, :2]), ep, "collaborative switching, run 0")
    plot_trajectories(fig.add_subplot(grid[0, 2]), ep)
    plot_network(fig.add_subplot(grid[1, 0]), ep, 0.0, walk.T)
    plot_network(fig.add_subplot(grid[1, 1]), ep, 150.0, 195.0)
    ax = fig.add_subplot(grid[1, 2])
    counts = np.array([(ep.code == s).mean(axis=1) for s in AgentState])
    ax.stackplot(ep.time, counts, colors=[STATE_COLOURS[s] for s in AgentState],
                 labels=[s.name for s in AgentState])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("fraction of robots")
    ax.set_xlim(0, walk.T)
    ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"cylinder10 (paper Fig. 7), alpha = {ALPHA:g}, seed {SEED}", fontsize=10)
    save_figure(fig, out / "fig7_walkers.png")
    plt.close(fig)
    return {"formation": {t: e.productivity for t, e in eps}, "walkers_run0": ep.productivity}


def run(out: Path, runs: int = RUNS, seed: int = SEED, recorded: int = 10,
        quick_search: bool = False) -> list[dict]:
    """Both experiments and their figures, written to ``out``; returns the table rows.
    ``recorded`` runs of the communication break are recorded step by step for its
    hysteresis (:func:`break_hysteresis`). The feedback rule's parameters come from
    ``out/feedback_search.csv`` (searched and added there if absent), or from a quick
    search with ``quick_search``."""
    t0 = time.perf_counter()
    rows = formation_experiment(runs, seed) + walkers_experiment(
        runs, seed, str(out / "feedback_search.csv"), quick_search)
    seconds = time.perf_counter() - t0
    rows += learned_rows(runs, seed, out / "policies")
    prov = (f"sacrifice hardware --runs {runs} --seed {seed}; presets formation3, cylinder10; "
            f"collaborative = adaptive on the effective rate; commit {commit()}; "
            f"experiments (without learned policies) {seconds:.1f} s")
    table = [{k: v for k, v in r.items() if k != "per_run"} for r in rows]
    write_atomic(out / "hardware.csv", csv_text(table, prov))
    per_run = [{"experiment": r["experiment"], "strategy": r["strategy"], "alpha": r["alpha"],
                "run": k, "productivity": float(v)}
               for r in rows for k, v in enumerate(r["per_run"])]
    write_atomic(out / "hardware_runs.csv", csv_text(per_run, prov))
    hysteresis = break_hysteresis(range(recorded))
    write_atomic(out / "hardware_break.csv", csv_text(hysteresis, prov))
    figures(out)
    return table


def break_hysteresis(seeds: range = range(10)) -> list[dict]:
    """The communication break of section 6.1, one recorded run per seed: how long after the
    break the dedicated PL (robot 1) keeps its role, and how often robots enter PL_dagger
    before the break and after the PL gave up (mode-switching again)."""
    cfg = make_config("formation3").replace(comm_off=((BREAK_AT, math.inf),))
    rows = []
    for seed in seeds:
        ep = record(cfg, _adaptive(ALPHA), seed=seed)
        pl = ep.code[:, 1] == AgentState.PL
        held = bool(pl[np.searchsorted(ep.time, BREAK_AT)])  # robot 1 is the PL at the break
        after = np.nonzero((ep.time > BREAK_AT) & ~pl)[0] if held else []
        left = float(ep.time[after[0]]) if len(after) else math.nan
        entered = (ep.code[1:] == AgentState.PL_dagger) & (ep.code[:-1] != AgentState.PL_dagger)
        t = ep.time[1:]
        before = int(entered[t <= BREAK_AT].sum())
        since = int(entered[t > left].sum()) if len(after) else 0
        rows.append({"seed": seed, "pl_at_break": held, "pl_held_until": left, "hysteresis_s": left - BREAK_AT,
                     "pl_dagger_entries_before_break": before,
                     "pl_dagger_entries_after_pl_left": since,
                     "seconds_after_pl_left": cfg.T - left if len(after) else 0.0,
                     "productivity": ep.productivity})
    return rows
