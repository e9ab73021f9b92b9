"""BenchMARL's MAPPO on the sacrifice env's BenchMARL task (the ``benchmarl`` extra).

    .venv-benchmarl/bin/python examples/benchmarl_mappo.py                 # 20 iterations
    .venv-benchmarl/bin/python examples/benchmarl_mappo.py --task paper_abm --iters 2

The task (:mod:`sacrifice_env.benchmarl`) is the native TorchRL env in its sweep setting;
BenchMARL brings the algorithm, the networks, the collection and the logging. Its CSV logs
and evaluation returns go to ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig

from sacrifice_env.benchmarl import SacrificeTask

ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig}


def main(argv=None) -> Experiment:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", choices=[t.name.lower() for t in SacrificeTask],
                        default="meanfield")
    parser.add_argument("--algorithm", choices=sorted(ALGORITHMS), default="mappo")
    parser.add_argument("--iters", type=int, default=20, help="BenchMARL iterations")
    parser.add_argument("--frames", type=int, default=6000, help="frames per iteration")
    parser.add_argument("--T", type=float, default=None, help="episode length (s) instead of the task's")
    parser.add_argument("--out", default="runs/benchmarl", help="BenchMARL's output folder")
    args = parser.parse_args(argv)
    task = SacrificeTask[args.task.upper()].get_from_yaml()
    if args.T is not None:
        task.config["T"] = args.T
    config = ExperimentConfig.get_from_yaml()
    config.max_n_iters, config.max_n_frames = args.iters, None
    config.on_policy_collected_frames_per_batch = args.frames
    config.on_policy_n_envs_per_worker = 10
    config.on_policy_minibatch_size = min(400, args.frames)
    config.evaluation_interval = args.frames * max(1, args.iters // 4)
    config.evaluation_episodes = 4
    config.render = False
    config.loggers = ["csv"]
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    Path(args.out).mkdir(parents=True, exist_ok=True)
    config.save_folder = args.out
    experiment = Experiment(task=task, algorithm_config=ALGORITHMS[args.algorithm].get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=config)
    experiment.run()
    print(f"{args.algorithm} on {args.task}: {experiment.n_iters_performed} iterations, "
          f"{experiment.total_frames} frames, logs in {experiment.folder_name}")
    return experiment


if __name__ == "__main__":
    main()
