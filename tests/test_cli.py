"""The sacrifice command line, the evaluation harness and the result writers."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from baselines import AdaptiveSwitching, FixedModes, IndividualSwitching, OptimalFixed
from sacrifice_env import analytic, make_config
from sacrifice_env import outputs as out_mod
from experiments.cli import main
from sacrifice_env.evaluate import evaluate, predict
from sacrifice_env.outputs import csv_text, read_csv, write_atomic
from sacrifice_env.memory import batch_bytes
from experiments.sweep import parse_values, run_sweep

SUBCOMMANDS = ("analytic", "evaluate", "sweep", "compare", "hardware", "reproduce")


def run(argv, capsys):
    code = main(argv)
    return code, capsys.readouterr().out


@pytest.mark.parametrize("sub", SUBCOMMANDS)
def test_every_subcommand_has_help(sub, capsys):
    with pytest.raises(SystemExit) as exc:
        main([sub, "--help"])
    assert exc.value.code == 0
    assert "usage: sacrifice " + sub in capsys.readouterr().out


def test_help_shows_each_subcommand_default_runs(capsys):
    for sub, runs in (("evaluate", 64), ("sweep", 1)):
        with pytest.raises(SystemExit):
            main([sub, "--help"])
        assert f"(default {runs})" in " ".join(capsys.readouterr().out.split())


def test_console_script_is_installed():
    exe = os.path.join(os.path.dirname(sys.executable), "sacrifice")
    done = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and all(s in done.stdout for s in SUBCOMMANDS)


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "--runs", "0"], "--runs must be int >= 1"),
    (["evaluate", "--seed", "-1"], "--seed must be int >= 0"),
    (["evaluate", "--alpha", "nan"], "--alpha must be float > 0"),
    (["evaluate", "--preset", "nope"], "invalid choice: 'nope'"),
    (["evaluate", "--set", "r_int"], "--set takes FIELD=VALUE"),
    (["evaluate", "--set", "bogus=1"], "unknown config field(s) ['bogus']; valid fields"),
    (["evaluate", "--set", "tau_p=-1"], "tau_p=-1 out of range"),
    (["evaluate", "--policy", "fixed"], "--policy fixed needs --n-pl"),
    (["evaluate", "--policy", "fixed", "--n-pl", "31"], "n_pl=31 out of range"),
    (["sweep", "--x", "r_int", "--y", "r_int"], "both 'r_int'"),
    (["sweep", "--x", "bogus"], "unknown config field 'bogus'"),
    (["sweep", "--x-values", "1:2"], "values for r_int must be"),
    (["sweep", "--y-values", "0:5.5:3"], "of integers"),
    (["analytic", "--r-int-min", "10", "--r-int-max", "1"], "--r-int-min must be below"),
    (["analytic", "--N", "1"], "--N must be int >= 2"),
])
def test_bad_arguments_are_usage_errors_naming_the_argument(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_a_sweep_that_would_not_fit_in_memory_says_so_before_it_starts(capsys, monkeypatch):
    import sacrifice_env.memory as memory
    import experiments.sweep as sweep

    monkeypatch.setattr(memory, "available_bytes", lambda: 10**8)
    started = []
    monkeypatch.setattr(sweep, "evaluate", lambda *a, **k: started.append(1))
    with pytest.raises(SystemExit):
        main(["sweep", "--runs", "50"])
    assert "GiB" in capsys.readouterr().err and not started


def test_analytic_json_matches_the_model(capsys):
    code, text = run(["analytic", "--points", "5", "--json"], capsys)
    rows = json.loads(text)
    assert code == 0 and len(rows) == 5
    for r in rows:
        assert r["adaptive"] == pytest.approx(
            float(analytic.adaptive_productivity(30, 0.04, r["r_int"], 100.0, 0.01)), rel=1e-12)
        assert r["optimum"] >= max(r["adaptive"], r["individual"], r["optimal_fixed_integer"]) - 1e-12


def test_evaluate_json_runs_a_small_setting(capsys):
    code, text = run(["evaluate", "--preset", "meanfield", "--set", "T=50.0", "--runs", "4",
                      "--policy", "individual", "--json"], capsys)
    out = json.loads(text)
    assert code == 0 and out["runs"] == 4 and 0.0 <= out["steady_mean"] <= 1.0
    assert out["mean_field"] == pytest.approx(0.2)


# --- the harness ----------------------------------------------------------------------------
def test_evaluate_is_reproducible_and_seed_dependent():
    cfg = make_config("meanfield", T=100.0)
    a = evaluate(AdaptiveSwitching(alpha=0.01), cfg, 8, seed=3)
    b = evaluate(AdaptiveSwitching(alpha=0.01), cfg, 8, seed=3)
    c = evaluate(AdaptiveSwitching(alpha=0.01), cfg, 8, seed=4)
    assert np.array_equal(a.episode, b.episode) and np.array_equal(a.steady, b.steady)
    assert not np.array_equal(a.episode, c.episode)


def test_evaluate_steady_and_episode_are_time_averages_of_the_series():
    cfg = make_config("paper_abm", T=20.0, initial_pl=5)
    res = evaluate(FixedModes(5), cfg, 6, seed=0)
    n = cfg.n_steps
    assert res.nl_fraction.shape == (n,)
    assert res.episode.mean() == pytest.approx(res.nl_fraction.mean(), rel=1e-12)
    assert res.steady.mean() == pytest.approx(res.nl_fraction[n // 2:].mean(), rel=1e-12)
    s = res.steady_summary
    assert s.ci95 == pytest.approx(2.5706 * s.std / math.sqrt(6), rel=1e-3)  # t(0.975, 5)


def test_evaluate_uses_the_policy_initial_configuration_and_per_run_overrides():
    cfg = make_config("meanfield", T=10.0)
    res = evaluate(FixedModes(30), cfg, 2, seed=0)
    assert res.config.initial_pl == 30 and np.all(res.episode == 0.0)  # all PLs: nobody works
    # paper_abm for 2 s < tau_L: nobody gets lost; the per-run masks replace the policy's
    # own (zero) PLs: run 0 keeps all DRs, run 1 is all PLs that never switch
    cfg = make_config("paper_abm", T=2.0)
    masks = torch.zeros((2, 30), dtype=torch.bool)
    masks[1] = True
    res = evaluate(FixedModes(0), cfg, 2, seed=0, initial_pl=masks)
    assert res.episode.tolist() == [1.0, 0.0]


def test_predict_maps_each_baseline_to_its_equation():
    cfg = make_config("meanfield", r_int=3.0)
    n = int(analytic.optimal_fixed_n_pl(30, 0.04, 3.0))
    assert predict(OptimalFixed(), cfg) == pytest.approx(
        float(analytic.fixed_mode_productivity(30, n, 0.04, 3.0)))
    assert predict(FixedModes(4), cfg) == pytest.approx(
        float(analytic.fixed_mode_productivity(30, 4, 0.04, 3.0)))
    assert predict(IndividualSwitching(), cfg) == pytest.approx(0.2)
    assert predict(AdaptiveSwitching(alpha=0.5), cfg) == pytest.approx(
        float(analytic.collaborative_productivity(30, 0.04, 3.0, 100.0, 0.5 / 3.0)))


def test_vectorized_sweep_matches_one_evaluation_per_cell_in_distribution():
    # a batched r_int x initial_pl grid against separate runs of the same cells: different
    # draws, so compare means within their standard errors
    cfg = make_config("meanfield", T=200.0)
    rows = run_sweep(FixedModes(0), cfg, "r_int", [1.0, 10.0], "initial_pl", [3, 10], 40, 0)
    assert [(r["r_int"], r["initial_pl"]) for r in rows] == [(1.0, 3), (1.0, 10), (10.0, 3), (10.0, 10)]
    for r in rows:
        alone = evaluate(FixedModes(r["initial_pl"]), cfg.replace(r_int=r["r_int"]), 40, seed=9)
        se = math.hypot(r["episode_std"], alone.episode_summary.std) / math.sqrt(40)
        assert abs(r["episode_mean"] - alone.episode_summary.mean) < 5 * se + 1e-9, r


def test_parse_values():
    assert parse_values("r_int", "1,2.5") == [1.0, 2.5]
    assert parse_values("r_int", "1:100:3:log") == pytest.approx([1.0, 10.0, 100.0])
    assert parse_values("initial_pl", "0:10:3") == [0, 5, 10]


def test_batch_memory_estimate_counts_the_windows():
    cfg = make_config("paper_abm")
    assert batch_bytes(cfg, 10) >= 10 * cfg.window_steps * 2 * cfg.N


# --- atomic outputs -------------------------------------------------------------------------
def test_write_atomic_leaves_the_old_file_whole_when_interrupted(tmp_path, monkeypatch):
    target = tmp_path / "table.csv"
    write_atomic(target, "old\n")
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would make it

    def boom(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(out_mod.os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        write_atomic(target, "new\n")
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["table.csv"]  # no temporary left behind


def test_csv_round_trip_keeps_provenance_out_of_the_rows(tmp_path):
    path = tmp_path / "t.csv"
    write_atomic(path, csv_text([{"a": 1, "b": "x"}], "made by a test"))
    assert path.read_text().startswith("# made by a test\n")
    assert read_csv(path) == [{"a": "1", "b": "x"}]


@pytest.mark.slow
def test_reproduce_quick_writes_every_file_with_provenance(tmp_path, capsys):
    code, _ = run(["reproduce", "--out-dir", str(tmp_path), "--quick"], capsys)
    assert code == 0
    names = {p.name for p in tmp_path.iterdir()}
    for name in ("fig4_analytic.csv", "fig4a.png", "fig4b.png", "fig5_sim.csv", "fig5a.png",
                 "fig5b.png", "fig5c.png", "compare_meanfield_rint1.csv",
                 "compare_meanfield_rint1.png", "hardware.csv", "hardware_runs.csv",
                 "hardware_break.csv", "fig6_formation_modes.png", "fig7_walkers.png",
                 "sensitivity_cylinder10.csv", "sensitivity_cylinder10.png", "README.md"):
        assert name in names
    for name in names:
        if name.endswith(".csv"):
            first = (tmp_path / name).read_text().splitlines()[0]
            assert first.startswith("# sacrifice ") and "commit" in first
        if name.endswith(".png"):
            assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    readme = (tmp_path / "README.md").read_text()
    assert readme.count("| reproduced |") + readme.count("| not reproduced") >= 7
    assert "## Paper vs project (section 6, the cylinder)" in readme


def test_csv_provenance_is_the_exact_command(tmp_path, capsys):
    out = tmp_path / "a.csv"
    assert main(["analytic", "--points", "3", "--out", str(out)]) == 0
    first = out.read_text().splitlines()[0]
    assert first.startswith(f"# sacrifice analytic --points 3 --out {out}; commit ")
    assert len(read_csv(out)) == 3


def test_reproduce_rebuilds_only_the_steps_asked_for(tmp_path):
    out = tmp_path / "res"
    # a folder no full rebuild has made: the README cannot be written, and the error says so
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--quick", "--steps", "fig4", "--out-dir", str(out)])
    assert exc.value.code == 2
    assert (out / "fig4a.png").exists() and not (out / "fig5_sim.csv").exists()
    timings = json.loads((out / "timings.json").read_text())
    assert list(timings) == ["Fig. 4"]  # kept as soon as the step was done
    with pytest.raises(SystemExit):
        main(["reproduce", "--steps", "nothing", "--out-dir", str(out)])
