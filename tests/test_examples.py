"""The scripts of ``examples/`` run, with tiny settings. Each is skipped where its library
is not installed: SB3 and SuperSuit come with the ``examples`` extra (the main
environment), BenchMARL with the ``benchmarl`` extra (its own environment), RLlib with
``ray[rllib]`` (its own environment, see the script)."""

from __future__ import annotations

import importlib
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(script: str, argv: list[str]):
    module = runpy.run_path(str(EXAMPLES / script), run_name="example")
    return module["main"](argv)


def _importable(module: str) -> bool:
    try:
        importlib.import_module(module)
    except ImportError:  # absent, or present without what it needs (ray without rllib's extras)
        return False
    return True


def _needs(*modules: str):
    missing = [m for m in modules if not _importable(m)]
    return pytest.mark.skipif(bool(missing), reason=f"needs {', '.join(missing)}")


@_needs("stable_baselines3", "supersuit")
def test_sb3_ppo_trains_and_is_evaluated_against_individual_switching():
    result = _run("sb3_ppo.py", ["--steps", "1920", "--T", "10", "--episodes", "1"])
    assert set(result) == {"ppo", "individual"}
    assert 0.0 <= result["ppo"] <= 1.0 and 0.0 < result["individual"] <= 1.0


@_needs("benchmarl")
def test_benchmarl_mappo_runs_two_iterations(tmp_path):
    experiment = _run("benchmarl_mappo.py", ["--iters", "2", "--frames", "40", "--T", "20",
                                             "--out", str(tmp_path)])
    assert experiment.n_iters_performed == 2 and experiment.total_frames == 80


@_needs("ray.rllib.algorithms.ppo")
def test_rllib_ppo_runs_one_iteration():
    results = _run("rllib_ppo.py", ["--iters", "1", "--T", "5", "--batch", "500"])
    assert len(results) == 1


def test_every_example_is_tested_here():
    scripts = {p.name for p in EXAMPLES.glob("*.py")}
    tested = {"sb3_ppo.py", "benchmarl_mappo.py", "rllib_ppo.py"}
    assert scripts == tested, sys.modules[__name__].__doc__
