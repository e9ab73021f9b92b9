"""Hardening of the files users share and the paths they give: policy files and checkpoints
load without running code, every bad file is one line naming it, and no output path that
cannot be written lets a job start."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import torch

from experiments.cli import main as cli_main
from train.files import FileFormatError, load
from train.mappo import main as train_main
from train.mappo import parse_args, train
from train.policy import LearnedPolicy

POLICIES = Path(__file__).resolve().parents[1] / "results" / "policies"
TINY = ["--preset", "paper_abm", "--set", "T=0.5", "--set", "N=4", "--num-envs", "2",
        "--total-iters", "1"]


class Planted:
    """An object whose unpickling would create a file: what a hostile policy file does."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    train(parse_args(TINY + ["--out", str(out)]))
    return out / "policy.pt"


def test_every_committed_policy_loads_without_unpickling_code():
    files = sorted(POLICIES.glob("**/*.pt"))
    assert files
    for f in files:
        torch.load(f, weights_only=True)  # raises on anything but tensors and plain data
        assert LearnedPolicy(f).N >= 2


def test_a_policy_file_with_a_pickled_callable_is_refused_before_it_runs(tmp_path, policy_file,
                                                                          capsys):
    saved = torch.load(policy_file, weights_only=True)
    marker = tmp_path / "ran"
    saved["extra"] = Planted(marker)
    evil = tmp_path / "evil.pt"
    torch.save(saved, evil)
    with pytest.raises(FileFormatError, match="refused without loading"):
        LearnedPolicy(evil)
    assert not marker.exists()
    # the same through the command line: one line and exit status 2, nothing run
    with pytest.raises(SystemExit) as exc:
        cli_main(["evaluate", "--policy", str(evil), "--runs", "1"])
    assert exc.value.code == 2 and not marker.exists()
    err = capsys.readouterr().err
    assert "evil.pt" in err and "Traceback" not in err


def _bad_files(tmp_path: Path, good: Path) -> dict[str, Path]:
    files = {}
    for name, data in (("empty", b""), ("garbage", b"not a torch file at all\n" * 10),
                       ("truncated", good.read_bytes()[:200])):
        files[name] = tmp_path / f"{name}.pt"
        files[name].write_bytes(data)
    for name, obj in (("dict", {"weights": torch.zeros(2)}), ("tensor", torch.zeros(3)),
                      ("no_actor", {"args": {}, "config": {}, "actor": {}})):
        buf = io.BytesIO()
        torch.save(obj, buf)
        files[name] = tmp_path / f"{name}.pt"
        files[name].write_bytes(buf.getvalue())
    return files


@pytest.mark.parametrize("name", ["empty", "garbage", "truncated", "dict", "tensor", "no_actor"])
def test_a_bad_policy_file_is_one_line_naming_it(name, tmp_path, policy_file, capsys):
    path = _bad_files(tmp_path, policy_file)[name]
    with pytest.raises(FileFormatError) as exc:
        LearnedPolicy(path)
    message = str(exc.value)
    assert str(path) in message and "\n" not in message
    with pytest.raises(SystemExit) as sysexit:
        cli_main(["evaluate", "--policy", str(path), "--runs", "1"])
    err = capsys.readouterr().err
    assert sysexit.value.code == 2 and str(path) in err and "Traceback" not in err


def test_a_policy_from_a_newer_version_names_the_options_it_does_not_know(tmp_path, policy_file):
    saved = torch.load(policy_file, weights_only=True)
    saved["args"]["future_option"] = 1
    path = tmp_path / "newer.pt"
    torch.save(saved, path)
    with pytest.raises(FileFormatError, match="future_option"):
        LearnedPolicy(path)


@pytest.mark.parametrize("problem", ["missing", "garbage", "foreign", "other_networks"])
def test_resume_from_a_bad_checkpoint_is_one_line_and_exit_2(problem, tmp_path, policy_file,
                                                             capsys):
    out = tmp_path / "run"
    args = TINY + ["--out", str(out)]
    if problem == "other_networks":
        train(parse_args(args + ["--hidden", "8"]))
        args += ["--hidden", "8"]
        ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
        ckpt["loss"] = {k: torch.zeros(1) for k in ckpt["loss"]}  # shapes that fit nothing
        torch.save(ckpt, out / "checkpoint.pt")
    elif problem != "missing":
        out.mkdir()
        target = out / "checkpoint.pt"
        if problem == "garbage":
            target.write_bytes(b"\x00" * 100)
        else:
            target.write_bytes(policy_file.read_bytes())  # a policy is not a checkpoint
    assert train_main(args + ["--total-iters", "2", "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "checkpoint" in err and "Traceback" not in err


def test_checkpoints_and_policies_hold_plain_data_only(policy_file):
    for f in (policy_file, policy_file.parent / "checkpoint.pt"):
        for kind in ("policy", "checkpoint"):
            if f.name.startswith(kind):
                assert isinstance(load(f, kind), dict)


@pytest.mark.parametrize("argv", [
    ["sweep", "--x", "r_int", "--x-values", "1", "--runs", "1", "--out", "{file}/x.csv"],
    ["analytic", "--out", "{file}/x.csv"],
    ["sweep", "--x", "r_int", "--x-values", "1", "--runs", "1", "--out", "{dir}"],
    ["compare", "--runs", "1", "--out-dir", "{file}/sub"],
    ["compare", "--runs", "1", "--out-dir", "{file}"],
    ["reproduce", "--quick", "--out-dir", "{file}/sub"],
    ["hardware", "--out-dir", "{file}/sub"],
])
def test_an_output_path_that_cannot_be_written_stops_before_any_work(argv, tmp_path, capsys,
                                                                     monkeypatch):
    import sacrifice_env.evaluate as evaluate_module

    def no_work(*args, **kwargs):
        raise AssertionError("the simulation started")

    monkeypatch.setattr(evaluate_module, "evaluate", no_work)
    monkeypatch.setattr(evaluate_module, "run_batch", no_work, raising=False)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(SystemExit) as exc:
        cli_main([a.replace("{file}", str(blocker)).replace("{dir}", str(tmp_path))
                  for a in argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and ("a_file" in err and "is a file" in err
                                    or "is a folder, not a file" in err)


def test_training_output_under_a_file_is_a_usage_error(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(SystemExit) as exc:
        train_main(TINY + ["--out", str(blocker / "run")])
    assert exc.value.code == 2 and "is a file" in capsys.readouterr().err


def test_when_a_write_fails_after_the_work_the_rows_are_printed(tmp_path, capsys, monkeypatch):
    import experiments.cli as cli

    def full_disk(path, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cli, "write_atomic", full_disk)
    with pytest.raises(SystemExit) as exc:
        cli_main(["analytic", "--points", "3", "--out", str(tmp_path / "a.csv")])
    captured = capsys.readouterr()
    assert exc.value.code == 1 and "No space left" in captured.err
    assert captured.out.count("\n") == 5  # provenance, header, three rows


@pytest.mark.parametrize("argv, prog", [(["train", "--help"], "sacrifice train"),
                                        (["trajectories", "--help"], "sacrifice trajectories")])
def test_help_of_the_subcommands_with_their_own_parsers(argv, prog, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(argv)
    assert exc.value.code == 0 and f"usage: {prog}" in capsys.readouterr().out


def test_trajectories_usage_errors_name_the_command_typed(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli_main(["trajectories", "--robots", "x"])
    assert "usage: sacrifice trajectories" in capsys.readouterr().err
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(SystemExit):
        cli_main(["trajectories", "--out", str(blocker / "t.npz")])
    assert "is a file" in capsys.readouterr().err


def test_when_compare_cannot_write_its_rows_are_printed(tmp_path, capsys, monkeypatch):
    import experiments.compare as compare

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(compare, "write_outputs", full_disk)
    with pytest.raises(SystemExit) as exc:
        cli_main(["compare", "--runs", "2", "--set", "T=2.0", "--json",
                  "--out-dir", str(tmp_path / "out")])
    captured = capsys.readouterr()
    assert exc.value.code == 1 and "No space left" in captured.err
    assert '"strategy"' in captured.out or '"policy"' in captured.out


def test_a_write_that_fails_inside_a_long_job_is_one_line(tmp_path, capsys, monkeypatch):
    import experiments.reproduce as reproduce

    def full_disk(out, **options):
        raise OSError(28, "No space left on device", str(out / "fig4a.png"))

    monkeypatch.setattr(reproduce, "reproduce", full_disk)
    with pytest.raises(SystemExit) as exc:
        cli_main(["reproduce", "--quick", "--out-dir", str(tmp_path / "res")])
    err = capsys.readouterr().err
    assert exc.value.code == 1 and "fig4a.png" in err and "Traceback" not in err


def test_the_torchrl_env_without_an_action_says_which_key_is_missing():
    from sacrifice_env import make_config
    from sacrifice_env.torchrl_env import SacrificeEnv

    env = SacrificeEnv(batch_size=2, config=make_config("meanfield", N=3, T=2.0))
    td = env.reset()
    with pytest.raises(ValueError, match=r'no \("agents", "action"\)'):
        env._step(td)
