"""The BenchMARL tasks (``sacrifice_env.benchmarl``): BenchMARL's MAPPO for two tiny
iterations on each, through BenchMARL's own ``Experiment``. Needs the ``benchmarl`` extra,
whose torchrl range is not the main environment's: ``.ci/run`` runs this file in a virtual
environment of its own (see the README), and elsewhere it is skipped."""

from __future__ import annotations

import pytest

pytest.importorskip("benchmarl")

from benchmarl.algorithms import IppoConfig, MappoConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402

from sacrifice_env import make_config  # noqa: E402
from sacrifice_env.benchmarl import SacrificeTask, register  # noqa: E402
from train.sweep import RECIPE, SPATIAL  # noqa: E402


def _tiny(tmp_path, frames: int) -> ExperimentConfig:
    tmp_path.mkdir(parents=True, exist_ok=True)
    config = ExperimentConfig.get_from_yaml()
    config.max_n_iters = 2
    config.max_n_frames = None
    config.on_policy_collected_frames_per_batch = frames
    config.on_policy_n_envs_per_worker = 2
    config.on_policy_n_minibatch_iters = 1
    config.on_policy_minibatch_size = frames
    config.evaluation = True
    config.evaluation_interval = frames
    config.evaluation_episodes = 1
    config.render = False
    config.loggers = ["csv"]
    config.create_json = False
    config.save_folder = str(tmp_path)
    config.checkpoint_at_end = False
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    return config


@pytest.mark.parametrize("task", list(SacrificeTask), ids=lambda t: t.name.lower())
def test_shipped_task_configs_are_the_sweeps_settings(task):
    loaded = task.get_from_yaml()
    fields = dict(loaded.config)
    decision_every = fields.pop("decision_every")
    cfg = make_config(fields.pop("preset"), **fields)
    env = loaded.get_env_fun(num_envs=3, continuous_actions=False, seed=0, device="cpu")()
    assert env.batch_size == (3,) and env.config == cfg
    assert loaded.max_steps(env) == -(-cfg.n_steps // env.decision_steps)
    assert env.decision_steps == (round(decision_every / cfg.dt) if decision_every else 1)
    assert loaded.group_map(env) == {"agents": [f"robot_{i}" for i in range(cfg.N)]}
    assert set(loaded.observation_spec(env)["agents"].keys()) == {"observation"}
    assert set(loaded.action_mask_spec(env)["agents"].keys()) == {"action_mask"}
    assert list(loaded.state_spec(env).keys()) == ["state"]
    # the episode length and decision interval train.sweep trains this preset with
    flags = (RECIPE | SPATIAL)[task.name.lower()]
    flag = lambda name, default: float(flags[flags.index(name) + 1]) if name in flags else default  # noqa: E731
    assert (cfg.T, decision_every) == (flag("--train-T", cfg.T), flag("--decision-every", 0.0))


@pytest.mark.parametrize("algorithm", [MappoConfig, IppoConfig], ids=["mappo", "ippo"])
def test_benchmarl_trains_two_tiny_iterations(algorithm, tmp_path):
    task = SacrificeTask.MEANFIELD.get_from_yaml()
    task.config.update(N=5, T=40.0)  # 20 decisions an episode
    experiment = Experiment(task=task, algorithm_config=algorithm.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(), seed=0,
                            config=_tiny(tmp_path, frames=40))
    experiment.run()
    assert experiment.n_iters_performed == 2
    assert experiment.total_frames == 80


def test_every_task_runs_one_tiny_mappo_iteration(tmp_path):
    for task in SacrificeTask:
        loaded = task.get_from_yaml()
        loaded.config.update(T=2.0)
        config = _tiny(tmp_path / task.name, frames=20)
        config.max_n_iters = 1
        config.evaluation = False
        experiment = Experiment(task=loaded, algorithm_config=MappoConfig.get_from_yaml(),
                                model_config=MlpConfig.get_from_yaml(),
                                critic_model_config=MlpConfig.get_from_yaml(), seed=0,
                                config=config)
        experiment.run()
        assert experiment.n_iters_performed == 1


def test_register_adds_the_tasks_to_benchmarls_registry():
    from benchmarl.environments import task_config_registry

    register()
    assert task_config_registry["sacrifice/meanfield"] is SacrificeTask.MEANFIELD
    assert {"sacrifice/paper_abm", "sacrifice/cylinder10"} <= set(task_config_registry)
