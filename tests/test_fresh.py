"""Every committed result is as new as the policies it reads (experiments.fresh)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from experiments.fresh import ROOT, reads, stale

POLICIES = ROOT / "results" / "policies"
needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def git(root: Path, *args: str) -> str:
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.org",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@example.org"}
    return subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True,
                          text=True, env=env).stdout


def commit_files(root: Path, files: dict[str, str], message: str) -> None:
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    git(root, "add", "-A")
    git(root, "-c", "commit.gpgsign=false", "commit", "-q", "--no-verify", "-m", message)


@needs_git
def test_every_committed_result_is_as_new_as_the_policies_it_reads():
    inside = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--is-shallow-repository"],
                            capture_output=True, text=True)
    if inside.returncode != 0 or inside.stdout.strip() != "false":
        pytest.skip("needs the project's whole git history")
    assert stale() == [], "rebuild these steps: sacrifice reproduce --steps ..."


def test_every_committed_policy_feeds_some_result():
    read = {f for files in reads(POLICIES).values() for f in files}
    policies = sorted(POLICIES.rglob("*.pt"))
    assert policies, "no committed policies"
    assert [str(f.relative_to(POLICIES)) for f in policies if f not in read] == []
    # and every result named is one that sacrifice reproduce writes
    missing = [name for name in reads(POLICIES) if not (ROOT / "results" / name).exists()]
    assert missing == []


@needs_git
def test_a_policy_committed_after_a_result_that_reads_it_makes_that_result_stale(tmp_path):
    git(tmp_path, "init", "-q")
    general = "results/policies/mappo_meanfield_general_seed0.pt"
    abm = "results/policies/mappo_paper_abm_rint10_seed0.pt"
    commit_files(tmp_path, {general: "a", abm: "a", "results/mix.csv": "1",
                            "results/pool.csv": "1"}, "policies and results")
    assert stale(tmp_path) == []
    # the generalist retrained: mix and pool read it
    commit_files(tmp_path, {general: "b"}, "generalist retrained")
    assert stale(tmp_path) == [("pool.csv", [general]), ("mix.csv", [general])]
    commit_files(tmp_path, {"results/mix.csv": "2"}, "mix rebuilt")
    assert stale(tmp_path) == [("pool.csv", [general])]
    # a per-point paper_abm policy is read by the pool step, not by the mix step
    commit_files(tmp_path, {"results/pool.csv": "2"}, "pool rebuilt")
    commit_files(tmp_path, {abm: "b"}, "paper_abm retrained")
    assert stale(tmp_path) == [("pool.csv", [abm])]
    # an earlier revision is judged on its own history
    assert stale(tmp_path, rev="HEAD~1") == []


@needs_git
def test_a_change_to_how_a_policy_acts_makes_every_result_that_reads_one_stale(tmp_path):
    git(tmp_path, "init", "-q")
    general = "results/policies/mappo_meanfield_general_seed0.pt"
    commit_files(tmp_path, {general: "a", "train/policy.py": "a", "train/mappo.py": "a",
                            "results/mix.csv": "1", "results/pool.csv": "1",
                            "results/fig4_analytic.csv": "1"}, "policies, code and results")
    assert stale(tmp_path) == []
    # the training code changes policies only through new policy files
    commit_files(tmp_path, {"train/mappo.py": "b"}, "training changed")
    assert stale(tmp_path) == []
    # the grid a policy decides on moved: both results that read a policy are stale, the
    # analytic figure, which reads none, is not
    commit_files(tmp_path, {"train/policy.py": "b"}, "decision grid moved")
    assert stale(tmp_path) == [("pool.csv", ["train/policy.py"]), ("mix.csv", ["train/policy.py"])]
    commit_files(tmp_path, {"results/mix.csv": "2", "results/pool.csv": "2"}, "rebuilt")
    assert stale(tmp_path) == []
