"""run_all: the points' values in order, or one error once every failure is printed."""

from __future__ import annotations

import pytest

from sacrifice_env.points import run_all


def _square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is refused")
    return x * x


def test_run_all_gives_the_values_in_the_points_order():
    assert run_all(_square_or_fail, [(4,), (1,), (2,)], progress=False) == [16, 1, 4]


def test_run_all_prints_each_failure_then_raises_naming_the_job(capsys):
    with pytest.raises(RuntimeError, match="my job: some cells failed"):
        run_all(_square_or_fail, [(1,), (3,), (4,)], what="cell", job="my job",
                progress=False)
    out = capsys.readouterr().out
    assert "cell (3,) failed: ValueError: three is refused" in out
    assert "1 of 3 cells failed" in out
