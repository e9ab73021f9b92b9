"""The kernels a run records, the warning on resuming under others, and train.rebuild."""

from __future__ import annotations

import warnings

import pytest
import torch

from train import rebuild
from train.mappo import machine, parse_args, train

# 6 robots for half a second of paper_abm, two iterations: a run of a few seconds
TINY = ["--preset", "paper_abm", "--set", "T=0.5", "--set", "N=6", "--num-envs", "4",
        "--minibatch", "100", "--total-iters", "2"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    train(parse_args(TINY + ["--out", str(out)]))
    return out


def test_policy_and_checkpoint_record_the_kernels_they_were_trained_with(run):
    now = machine()
    assert now["torch"] == torch.__version__
    assert now["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    for name in ("policy.pt", "checkpoint.pt"):
        assert torch.load(run / name, weights_only=True)["machine"] == now


def test_resuming_a_checkpoint_of_other_kernels_warns_and_says_how_to_pick_them(tmp_path):
    train(parse_args(TINY + ["--total-iters", "1", "--out", str(tmp_path)]))
    path = tmp_path / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    other = "AVX2" if machine()["cpu_capability"] != "AVX2" else "AVX512"
    ckpt["machine"] = {**ckpt["machine"], "cpu_capability": other}
    torch.save(ckpt, path)
    with pytest.warns(UserWarning, match=f"cpu_capability '{other}' -> .*ATEN_CPU_CAPABILITY="
                                         f"{other.lower()}"):
        rows = train(parse_args(TINY + ["--out", str(tmp_path), "--resume"]))
    assert [r["iteration"] for r in rows] == [1, 2]


def test_resuming_a_checkpoint_of_the_same_kernels_does_not_warn(tmp_path):
    train(parse_args(TINY + ["--total-iters", "1", "--out", str(tmp_path)]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        train(parse_args(TINY + ["--out", str(tmp_path), "--resume"]))


def test_rebuild_finds_a_run_it_reproduces_and_one_whose_log_it_does_not(run, tmp_path, capsys):
    assert rebuild.main([str(run / "policy.pt")]) == 0
    assert capsys.readouterr().out.startswith(f"same     {run / 'policy.pt'}")
    # the same policy beside a log whose first entropy is one ulp off
    policy = tmp_path / "other.pt"
    policy.write_bytes((run / "policy.pt").read_bytes())
    header, first, *rest = (run / "log.csv").read_text().splitlines()
    columns, values = header.split(","), first.split(",")
    at = columns.index("entropy")
    values[at] = repr(float.__float__(torch.nextafter(torch.tensor(float(values[at]),
                      dtype=torch.float64), torch.tensor(1.0, dtype=torch.float64)).item()))
    (tmp_path / "other.log.csv").write_text("\n".join([header, ",".join(values), *rest]) + "\n")
    assert rebuild.main([str(run / "policy.pt"), str(policy)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("same") and lines[1].startswith(f"differs  {policy}")
    assert "entropy logged" in lines[1]


def test_rebuild_refuses_a_file_without_its_log_or_not_a_policy(run, tmp_path, capsys):
    lone = tmp_path / "lone.pt"
    lone.write_bytes((run / "policy.pt").read_bytes())
    assert rebuild.main([str(lone)]) == 2
    assert "no training log" in capsys.readouterr().err
    junk = tmp_path / "junk.pt"
    junk.write_text("not a policy")
    (tmp_path / "junk.log.csv").write_text((run / "log.csv").read_text())
    assert rebuild.main([str(junk)]) == 2
    assert "policy file" in capsys.readouterr().err
    assert rebuild.main([str(tmp_path / "absent.pt")]) == 2
    assert "not found" in capsys.readouterr().err
    (tmp_path / "lone.log.csv").write_text("iteration,entropy\n1,high\n")
    assert rebuild.main([str(lone)]) == 2
    assert "no first iteration with numbers" in capsys.readouterr().err
