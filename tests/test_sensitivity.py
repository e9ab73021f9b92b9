"""Section 6.2's sensitivity to the geometry (issue #14, scenario 7): the interaction
structure it reports, checked against what the geometry alone allows."""

from __future__ import annotations

import math

import torch

from experiments import sensitivity
from sacrifice_env import Simulator, make_config
from sacrifice_env.outputs import csv_text


def test_no_communication_leaves_every_robot_isolated():
    cfg = make_config("cylinder10", T=20.0, comm_off=((0.0, math.inf),))
    net = sensitivity.network(cfg, runs=2, seed=0)
    assert net == {"pairs_interacting": 0.0, "isolated_per_run": 10.0,
                   "runs_with_isolated": 1.0, "interactions_per_robot_s": 0.0}


def test_certain_detection_makes_every_pair_in_sight_interact():
    # detection in every step a pair is in sight: the pairs that interact are exactly those
    # the line-of-sight table ever has in sight
    cfg = make_config("cylinder10", T=20.0, detection_rate=1e3)
    net = sensitivity.network(cfg, runs=3, seed=5)
    state = Simulator(cfg).init(3, torch.Generator().manual_seed(5))
    in_sight = state.sight[:, 1:].any(dim=1).sum(dim=1).double().mean().item()
    assert net["pairs_interacting"] == in_sight > 0
    # and each robot interacts once a step per partner in sight
    per_robot = state.sight[:, 1:].sum(dim=(1, 2)).double() * 2 / cfg.N
    assert abs(net["interactions_per_robot_s"] - float(per_robot.mean()) / cfg.T) < 1e-9


def test_the_sweep_has_one_row_per_geometry_and_the_defaults_once():
    default = make_config("cylinder10")
    for quick in (False, True):
        rows = sensitivity.settings(quick)
        keys = [tuple(f.get(k, getattr(default, k)) for k in sensitivity.ONE_AT_A_TIME)
                for f in rows]
        assert len(keys) == len(set(keys))
        assert (default.sensing_range, default.detection_rate, default.body_radius) in keys


def test_the_readme_marks_the_settings_inside_the_papers_interval(tmp_path):
    base = dict(detection_rate=2.0, body_radius=0.01, varied="sensing_range", default=False,
                collaborative_ci95=0.01, individual=0.13, individual_ci95=0.0, runs=30,
                pairs_interacting=40.0, isolated_per_run=0.5, runs_with_isolated=0.4,
                interactions_per_robot_s=0.2)
    rows = [dict(base, sensing_range=0.1, collaborative=0.25),
            dict(base, sensing_range=0.5, collaborative=0.45)]
    (tmp_path / "sensitivity_cylinder10.csv").write_text(csv_text(rows, "hand-made"))
    table = [line for line in sensitivity.readme_section(tmp_path) if line.startswith("| 0.")]
    assert "**0.250 ± 0.010**" in table[0] and "**" not in table[1]
