"""The section 6 experiments: what they measure, on short runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from baselines import IndividualSwitching
from experiments import hardware
from sacrifice_env import AgentState, Simulator, make_config
from sacrifice_env.outputs import read_csv


def test_central_robot_has_the_most_line_of_sight_partners():
    cfg = make_config("cylinder10", T=20.0)
    runs, seed = 3, 5
    central = hardware.central_robot(cfg, runs, seed)
    sim = Simulator(cfg)
    state = sim.init(runs, torch.Generator().manual_seed(seed))
    degree = sum(sim.interaction_model.visible(state, torch.full((runs,), k)).sum(2)
                 for k in range(cfg.n_steps + 1))
    assert torch.equal(degree.max(dim=1).values, degree[torch.arange(runs), central])


def test_recorded_episode_matches_its_own_productivity_and_events():
    cfg = make_config("formation3", T=30.0)
    ep = hardware.record(cfg, IndividualSwitching())
    assert ep.code.shape == (cfg.n_steps + 1, 3) and ep.positions.shape == (cfg.n_steps + 1, 3, 3)
    # the productivity is the time average of the not-lost fraction after each step
    nl = (ep.code[1:] == AgentState.DR_NotLost).mean()
    assert math.isclose(ep.productivity, nl, rel_tol=1e-9)
    # the formation: only the middle robot's links carry interactions
    pairs = {tuple(sorted(e[1:])) for e in ep.events.tolist()}
    assert pairs and pairs <= {(0, 1), (1, 2)}


@pytest.mark.slow
def test_hardware_command_writes_its_tables_figures_and_readme_section(tmp_path):
    hardware.run(tmp_path, runs=2, seed=0, recorded=2, quick_search=True)
    for name in ("hardware.csv", "hardware_runs.csv", "hardware_break.csv",
                 "fig6_formation_modes.png", "fig7_walkers.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    rows = read_csv(tmp_path / "hardware.csv")
    per_run = read_csv(tmp_path / "hardware_runs.csv")
    for r in rows:
        values = [float(p["productivity"]) for p in per_run
                  if p["strategy"] == r["strategy"] and p["alpha"] == r["alpha"]
                  and p["experiment"] == r["experiment"]]
        assert len(values) == int(r["runs"]) == 2
        assert math.isclose(np.mean(values), float(r["mean"]), rel_tol=1e-9)
        assert 0.0 <= float(r["mean"]) <= 1.0
    fixed = next(r for r in rows if r["strategy"] == "fixed")
    individual = next(r for r in rows if r["experiment"] == "walkers" and r["strategy"] == "individual")
    assert float(fixed["mean"]) < float(individual["mean"])
    text = "\n".join(hardware.readme_section(tmp_path))
    assert "0.278 ± 0.046" in text and "nan" not in text.lower().replace("nanmedian", "")



def test_hardware_command_rejects_too_few_runs(capsys):
    from experiments.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["hardware", "--runs", "1"])
    assert exc.value.code == 2
    assert "--runs" in capsys.readouterr().err
