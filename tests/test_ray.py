"""Independent points as Ray tasks (``--ray``): a local Ray with 2 CPUs runs tiny training
and evaluation points, which give the same results as the local run, and a failing point is
reported while the others finish. Needs the ``ray`` extra; skipped without it."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest
import torch

ray = pytest.importorskip("ray")

from experiments.sweep import run_sweep  # noqa: E402
from baselines import AdaptiveSwitching  # noqa: E402
from sacrifice_env import make_config  # noqa: E402
from sacrifice_env.points import report, run  # noqa: E402
from train import files  # noqa: E402
from train.mappo import TIMING_KEYS  # noqa: E402
from train.sweep import main as sweep_main  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    # the workers import this module's helper by name, so they need its folder on the path
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(Path(__file__).parent)}})
    yield
    ray.shutdown()


def square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is refused")
    return x * x


def test_a_failing_point_is_reported_and_the_others_finish(capsys):
    outcomes = run(square_or_fail, [(1,), (3,), (4,)], ray="auto", progress=False)
    assert [o.value for o in outcomes] == [1, None, 16]
    assert outcomes[1].error == "ValueError: three is refused"
    assert report(outcomes) == 1
    assert "point (3,) failed: ValueError: three is refused" in capsys.readouterr().out
    # the same outcomes locally
    local = run(square_or_fail, [(1,), (3,), (4,)], progress=False)
    assert [(o.value, o.error) for o in local] == [(o.value, o.error) for o in outcomes]


TINY = "--set T=5.0 --train-T 2.5 --num-envs 2 --total-iters 2 --eval-runs 2"


def _log_rows(path):
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in rows]


def test_training_points_on_ray_match_the_local_run(tmp_path):
    common = ["--preset", "meanfield", "--algo", "mappo", "--r-int", "0.3", "1",
              "--seeds", "0", "--train-args", TINY]
    for where, extra in (("ray", ["--ray", "auto"]), ("local", [])):
        assert sweep_main(common + ["--policies", str(tmp_path / where / "p"),
                                    "--work", str(tmp_path / where / "w"), *extra]) == 0
    for name in ("mappo_meanfield_rint0.3_seed0", "mappo_meanfield_rint1_seed0"):
        a = files.load(tmp_path / "ray" / "p" / f"{name}.pt", "policy")
        b = files.load(tmp_path / "local" / "p" / f"{name}.pt", "policy")
        ta, tb = files.tensors(a["actor"]), files.tensors(b["actor"])
        assert ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)
        assert _log_rows(tmp_path / "ray" / "p" / f"{name}.log.csv") == \
            _log_rows(tmp_path / "local" / "p" / f"{name}.log.csv")


def test_a_failing_training_point_exits_1_and_a_rerun_redoes_only_it(tmp_path, capsys):
    args = ["--preset", "meanfield", "--algo", "mappo", "--r-int", "0.3", "--seeds", "0", "1",
            "--policies", str(tmp_path / "p"), "--work", str(tmp_path / "w"), "--ray", "auto",
            "--train-args", TINY]
    # seed 1's work folder is a file: its run cannot write its checkpoints
    (tmp_path / "w").mkdir()
    (tmp_path / "w" / "mappo_meanfield_rint0.3_seed1").write_text("in the way")
    assert sweep_main(args) == 1
    out = capsys.readouterr().out
    assert "1 of 2 training runs failed" in out and "seed1" not in out.split("failed")[0].split("[")[-1]
    done = tmp_path / "p" / "mappo_meanfield_rint0.3_seed0.pt"
    assert done.exists() and not (tmp_path / "p" / "mappo_meanfield_rint0.3_seed1.pt").exists()
    stamp = done.stat().st_mtime_ns
    (tmp_path / "w" / "mappo_meanfield_rint0.3_seed1").unlink()
    assert sweep_main(args) == 0
    assert (tmp_path / "p" / "mappo_meanfield_rint0.3_seed1.pt").exists()
    assert done.stat().st_mtime_ns == stamp  # the finished point was not trained again


def test_an_evaluation_sweep_on_ray_gives_the_local_rows():
    cfg = make_config("meanfield", T=20.0, N=6)
    args = (AdaptiveSwitching(alpha=1.0), cfg, "tau_p", [5.0, 10.0], "initial_pl", [0, 2], 3, 0)
    assert run_sweep(*args, ray="auto") == run_sweep(*args)
