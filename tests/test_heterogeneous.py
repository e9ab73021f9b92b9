"""Heterogeneous robots (issue #14, scenario 3): per-robot r_L and tau_p.

Exact transitions from hand-built states, the closed forms against brute force and against
simulation, bad input, and the API checks on configs with the two extra observation columns.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from baselines import IndividualSwitching, OptimalFixed, Policy
from baselines.base import check_obs
from conftest import assert_same_state, codes, no_switch, set_robot, switch_of
from sacrifice_env import (OBS_DIM, OBS_FIELDS, TYPE_FIELDS, AgentState, Simulator, analytic,
                           make_config)
from sacrifice_env.evaluate import evaluate, predict
from sacrifice_env.torchrl_env import SacrificeEnv

NL, LOST, PD, PL = (AgentState.DR_NotLost, AgentState.DR_Lost, AgentState.PL_dagger,
                    AgentState.PL)


class Keep(Policy):
    """Nobody ever switches; the config's initial_pl says who the PLs are."""

    name = "keep"

    def act(self, obs):
        return torch.zeros(obs.shape[:2], dtype=torch.bool)


def _first_steps(sim, state, code, steps, gen, before_each=None):
    """The step (1 ..) at which each robot first shows ``code``, with nobody switching;
    ``before_each`` is called before every step."""
    first = {}
    for step in range(1, steps + 1):
        if before_each is not None:
            before_each()
        sim.step(state, no_switch(sim), gen)
        for i, c in enumerate(codes(sim, state)):
            if c == code and i not in first:
                first[i] = step
    return first


def _sim(**fields):
    base = dict(N=3, dt=1.0, T=200.0, loss="deterministic", r_L=0.1, interactions="poisson",
                r_int=0.0, tau_p=4.0, pl_dagger="deterministic")
    base.update(fields)
    return Simulator(make_config(None, **base))


def test_each_robot_is_lost_its_own_tau_L_after_a_fix():
    # tau_L = 10 steps; factors 2, 1, 0.5 make it 5, 10 and 20 steps
    sim = _sim(r_L_factor=(2.0, 1.0, 0.5))
    assert sim.cfg.tau_L_steps_per_agent == (5.0, 10.0, 20.0)
    state = sim.init(1)
    for i in range(3):
        set_robot(sim, state, i, "DR", age=0, err=0.0)
    lost_at = _first_steps(sim, state, LOST, 24, torch.Generator().manual_seed(0))
    # lost strictly after tau_L: at the first step whose age exceeds it
    assert lost_at == {0: 6, 1: 11, 2: 21}


def test_each_robots_pl_dagger_lasts_its_own_tau_p_and_its_progress_follows():
    # tau_p = 4 steps; factors 0.5, 1, 2 make PL_dagger last 2, 4 and 8 steps
    sim = _sim(tau_p_factor=(0.5, 1.0, 2.0))
    assert sim.cfg.tau_p_steps_per_agent == (2, 4, 8)
    state = sim.init(1)
    gen = torch.Generator().manual_seed(0)
    for i in range(3):
        set_robot(sim, state, i, "DR", age=50)  # lost
    sim.step(state, switch_of(sim, [0, 1, 2]), gen)
    progress = OBS_FIELDS.index("pl_dagger_progress")

    def check_progress():
        obs = sim.observe(state)[0]
        for i, tau in enumerate((2.0, 4.0, 8.0)):
            if codes(sim, state)[i] == PD:
                elapsed = float(state.pd_elapsed[0, i])
                assert float(obs[i, progress]) == pytest.approx(min(1.0, elapsed / tau))

    became_pl = _first_steps(sim, state, PL, 9, gen, check_progress)
    # the switch step starts PL_dagger; it ends after its own number of steps
    assert became_pl == {0: 1, 1: 3, 2: 7}


def test_exponential_pl_dagger_durations_scale_with_each_robots_factor():
    cfg = make_config("meanfield", N=4, tau_p_factor=(0.5, 1.0, 2.0, 4.0), pl_dagger="exponential")
    sim = Simulator(cfg)
    state = sim.init(20_000, torch.Generator().manual_seed(1))
    seconds = sim.draw(state, torch.Generator().manual_seed(2)).pd_steps.double() * cfg.dt
    means = seconds.mean(dim=0).numpy()
    # ceil to whole steps adds about dt / 2; 5 standard errors of an exponential mean
    expected = np.array(cfg.tau_p_per_agent) + cfg.dt / 2
    assert np.all(np.abs(means - expected) < 5 * expected / np.sqrt(20_000)), (means, expected)


def test_each_robot_observes_its_own_factors_after_the_papers_columns():
    cfg = make_config("paper_abm", N=3, r_L_factor=(0.5, 1.0, 3.0))
    assert cfg.obs_fields == OBS_FIELDS + TYPE_FIELDS and cfg.obs_dim == OBS_DIM + 2
    sim = Simulator(cfg)
    obs = sim.observe(sim.init(2))
    assert obs.shape == (2, 3, OBS_DIM + 2)
    assert obs[..., OBS_DIM].tolist() == [[0.5, 1.0, 3.0]] * 2
    assert obs[..., OBS_DIM + 1].tolist() == [[1.0, 1.0, 1.0]] * 2  # tau_p_factor not given
    high = sim.observation_high()
    assert high[OBS_DIM:].tolist() == [3.0, 1.0]


@pytest.mark.parametrize("loss", ["deterministic", "poisson"])
def test_factors_of_one_step_exactly_as_the_homogeneous_swarm(loss):
    plain = make_config("paper_abm", N=5, T=4.0, loss=loss, interactions="poisson")
    ones = plain.replace(r_L_factor=(1.0,) * 5, tau_p_factor=(1.0,) * 5)
    sims = [Simulator(c) for c in (plain, ones)]
    gens = [torch.Generator().manual_seed(3) for _ in sims]
    states = [s.init(8, g) for s, g in zip(sims, gens)]
    actions = torch.Generator().manual_seed(4)
    for t in range(plain.n_steps):
        switch = torch.rand((8, 5), generator=actions) < 0.05
        for s, st, g in zip(sims, states, gens):
            s.step(st, switch, g)
        assert_same_state(states[0], states[1], f"step {t}")
    obs = [s.observe(st) for s, st in zip(sims, states)]
    assert torch.equal(obs[0], obs[1][..., :OBS_DIM])


def test_heterogeneous_eq_2_reduces_to_eq_2_and_its_optimum_is_the_brute_force_one():
    N, r_int = 6, 2.0
    same = np.full(N, 0.3)
    for n_pl in range(1, N):
        pl = np.arange(N) < n_pl
        assert analytic.heterogeneous_fixed_productivity(same, pl, r_int) == pytest.approx(
            float(analytic.fixed_mode_productivity(N, n_pl, 0.3, r_int)), rel=1e-12)
    rates = np.array([0.05, 0.9, 0.2, 0.4, 2.0, 0.1])
    best, pls = analytic.heterogeneous_fixed_optimum(rates, r_int)
    brute = max(
        (analytic.heterogeneous_fixed_productivity(rates, np.isin(np.arange(N), subset), r_int),
         subset)
        for n in range(1, N) for subset in itertools.combinations(range(N), n))
    assert best == pytest.approx(brute[0], rel=1e-12) and pls == brute[1]
    # the PLs are the robots that get lost fastest
    assert set(pls) == set(np.argsort(-rates)[:len(pls)])


def test_optimal_fixed_makes_the_fastest_lost_robots_pls_and_matches_the_closed_form():
    # robots alternate between good (r_L / 4) and poor (4 r_L) navigators; at r_int = 3 the
    # best fixed configuration takes only poor ones as PLs
    factors = (0.25, 4.0) * 15
    cfg = make_config("meanfield", r_int=3.0, T=4000.0, r_L_factor=factors)
    pls = OptimalFixed().initial_pl(cfg)
    assert all(factors[i] == 4.0 for i in pls)
    sim = evaluate(OptimalFixed(), cfg, 32, seed=5).steady_summary
    theory = predict(OptimalFixed(), cfg)
    # the statistical tests' tolerance for eq. (2) (tests/test_statistics.py): 3%
    assert sim.mean == pytest.approx(theory, rel=0.03), (sim, theory)
    # the same count on the good navigators is worth much less, as the closed form says
    good = tuple(i for i in range(30) if factors[i] == 0.25)[:len(pls)]
    wrong = evaluate(Keep(), cfg.replace(initial_pl=good), 32, seed=5).steady_summary
    mask = np.isin(np.arange(30), good)
    assert wrong.mean == pytest.approx(
        analytic.heterogeneous_fixed_productivity(cfg.r_L_per_agent, mask, 3.0), rel=0.03)
    assert wrong.mean < sim.mean - 10 * (sim.ci95 + wrong.ci95)


def test_individual_switching_of_mixed_robots_is_the_mean_of_their_eq_6():
    cfg = make_config("meanfield", r_int=1.0, T=4000.0, r_L_factor=(0.5, 2.0) * 15,
                      tau_p_factor=(0.5, 1.0, 2.0) * 10)
    sim = evaluate(IndividualSwitching(), cfg, 32, seed=6).steady_summary
    theory = analytic.heterogeneous_individual_productivity(cfg.r_L_per_agent, cfg.tau_p_per_agent)
    assert predict(IndividualSwitching(), cfg) == theory
    assert sim.mean == pytest.approx(theory, rel=0.03), (sim, theory)
    # eq. 6 at the mean r_L and tau_p is not the mean of eq. 6: the robots must be counted
    # one by one
    assert abs(theory - float(analytic.individual_switching_productivity(
        np.mean(cfg.r_L_per_agent), np.mean(cfg.tau_p_per_agent)))) > 0.02
    with pytest.raises(ValueError, match="heterogeneous"):
        from baselines import AdaptiveSwitching
        predict(AdaptiveSwitching(alpha=0.03), cfg)


@pytest.mark.parametrize("field, bad, match", [
    ("r_L_factor", (1.0, 2.0), "exactly N=3"),
    ("r_L_factor", (1.0, 2.0, 0.0), r"r_L_factor\[2\]=0.0 out of range"),
    ("r_L_factor", (1.0, float("nan"), 1.0), r"r_L_factor\[1\]"),
    ("r_L_factor", (1.0, 200.0, 1.0), r"\[0.01, 100\]"),
    ("r_L_factor", "1,1,1", "r_L_factor='1,1,1' out of range"),
    ("r_L_factor", 2.0, "exactly N=3"),
    ("tau_p_factor", (1.0, True, 1.0), r"tau_p_factor\[1\]"),
    ("tau_p_factor", (1.0, 1.0, 1e-3), r"tau_p_factor\[2\]"),
])
def test_bad_factors_are_rejected_naming_the_field(field, bad, match):
    with pytest.raises(ValueError, match=match):
        make_config("paper_abm", N=3, **{field: bad})


def test_tau_p_times_its_factor_stays_in_tau_ps_range():
    with pytest.raises(ValueError, match=r"tau_p \* factor"):
        make_config("paper_abm", N=2, tau_p=1e11, tau_p_factor=(1.0, 50.0))


def test_r_L_factor_needs_a_loss_rate():
    with pytest.raises(ValueError, match="r_L_factor needs a loss model with a rate"):
        make_config("cylinder10", r_L_factor=(1.0,) * 10)
    # tau_p_factor works in the spatial model too
    assert make_config("cylinder10", tau_p_factor=(1.0, 2.0) * 5).obs_dim == OBS_DIM + 2


def test_the_baselines_read_heterogeneous_observations_and_refuse_other_widths():
    check_obs(torch.zeros(1, 3, OBS_DIM + 2))
    check_obs(torch.zeros(1, 3, OBS_DIM + 4))  # and both observation options
    for width in (OBS_DIM - 1, OBS_DIM + 5, 3):
        with pytest.raises(ValueError, match=f"D = {OBS_DIM} .* {OBS_DIM + 4} at most"):
            check_obs(torch.zeros(1, 3, width))


def test_torchrl_env_with_heterogeneous_robots_passes_check_env_specs():
    env = SacrificeEnv(batch_size=3, preset="paper_abm", T=0.5, N=4,
                       r_L_factor=(0.5, 1.0, 2.0, 4.0), tau_p_factor=(1.0, 0.5, 1.0, 2.0))
    check_env_specs(env, seed=0)
    assert env.observation_spec["agents", "observation"].shape == (3, 4, OBS_DIM + 2)
    assert env.observation_spec["state"].shape == (3, 4 * (OBS_DIM + 2) + 4)


def test_training_on_heterogeneous_robots_gives_an_actor_that_reads_the_factors(tmp_path):
    from train.mappo import parse_args, train
    from train.policy import LearnedPolicy

    fields = ["--preset", "paper_abm", "--set", "T=2.0", "--set", "N=4",
              "--set", "r_L_factor=(0.5,1.0,2.0,4.0)", "--num-envs", "2", "--total-iters", "1",
              "--out", str(tmp_path)]
    train(parse_args(fields))
    policy = LearnedPolicy(tmp_path / "policy.pt")
    obs = torch.rand(2, 4, OBS_DIM + 2)
    other = obs.clone()
    other[..., OBS_DIM] += 1.0  # another r_L factor
    assert not torch.equal(policy._net(obs), policy._net(other))
    cfg = make_config("paper_abm", T=2.0, N=4, r_L_factor=(0.5, 1.0, 2.0, 4.0))
    assert evaluate(policy, cfg, 2, seed=0).runs == 2
    # it is refused where there are no factors to read
    with pytest.raises(ValueError, match="observation columns"):
        evaluate(policy, cfg.replace(r_L_factor=None), 2, seed=0)
    # a policy of the paper's columns runs on heterogeneous observations, reading the first
    # nine
    train(parse_args(fields[:6] + fields[8:-1] + [str(tmp_path / "plain")]))
    plain = LearnedPolicy(tmp_path / "plain" / "policy.pt")
    assert plain.obs_fields == OBS_FIELDS
    assert torch.equal(plain._net(obs), plain._net(other))
    assert evaluate(plain, cfg, 2, seed=0).runs == 2
    with pytest.raises(SystemExit):
        parse_args(fields[:-2] + ["--train-set", "r_L_factor=None", "--out", str(tmp_path / "b")])


def test_the_sweep_trains_mappo_on_a_task_with_the_tasks_config(tmp_path):
    from sacrifice_env.tasks import task
    from train import sweep
    from train.mappo import _configs, parse_args

    name = "heterogeneous.meanfield"
    flags = sweep.settings("mappo", "meanfield", sweep.task_point(name))
    args = parse_args(["--preset", "meanfield", "--out", str(tmp_path), *flags])
    evaluated, trained = _configs(args)
    assert evaluated == task(name).config and trained == task(name).config.replace(T=1000.0)
    # the rest is the recipe of the meanfield points
    point = parse_args(["--preset", "meanfield", "--out", str(tmp_path),
                        *sweep.settings("mappo", "meanfield", 3.0)])
    for field in ("total_iters", "minibatch", "gamma", "lmbda", "decision_every", "num_envs"):
        assert getattr(args, field) == getattr(point, field), field
    fast = "--set T=4.0 --train-T 2 --num-envs 2 --total-iters 1 --eval-runs 2 --eval-every 1"
    assert sweep.main(["--task", name, "--seeds", "3", "--policies", str(tmp_path / "pol"),
                       "--work", str(tmp_path / "work"), "--train-args", fast]) == 0
    assert [p.name for p in (tmp_path / "pol" / "tasks").glob("*.pt")] == [
        f"mappo_task_{name}_seed3.pt"]
