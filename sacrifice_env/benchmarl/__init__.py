"""BenchMARL tasks for the sacrifice env (needs the ``benchmarl`` extra).

BenchMARL's custom-task route: :class:`SacrificeTask` is the enum of tasks, each with a
YAML config shipped in ``conf/sacrifice/``, and :class:`SacrificeClass` builds the native
TorchRL env (:class:`sacrifice_env.torchrl_env.SacrificeEnv`, vectorised, one group
``"agents"`` with the global ``"state"`` and the action mask) and tells BenchMARL its specs.

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from sacrifice_env.benchmarl import SacrificeTask

    experiment = Experiment(task=SacrificeTask.MEANFIELD.get_from_yaml(),
                            algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(),
                            seed=0, config=ExperimentConfig.get_from_yaml())
    experiment.run()

The tasks are the training settings of ``train.sweep`` (a config of the env, the episode
length of training and the decision interval, tau_p / 50):

- ``meanfield``: the Fig. 4 parameters at r_int = 1, T = 1000 s, decisions every 2 s;
- ``paper_abm``: the paper's agent-based simulation at r_int = 10, T = 200 s, decisions
  every 0.2 s;
- ``cylinder10``: the ten walkers of section 6.2, T = 200 s, decisions every 0.4 s.

Every field of a task's YAML but ``decision_every`` is a config field of
:func:`sacrifice_env.make_config` (``preset`` included), so any other setting is a new YAML
file: ``SacrificeTask.MEANFIELD.get_from_yaml("my_task.yaml")``. :func:`register` adds the
tasks to BenchMARL's registry under ``sacrifice/<task>``, for its hydra command line.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Callable

from benchmarl.environments.common import Task, TaskClass
from benchmarl.utils import _read_yaml_config
from torchrl.data import Composite
from torchrl.envs import EnvBase

from ..config import make_config, steps_for
from ..torchrl_env import SacrificeEnv

CONF = Path(__file__).parent / "conf" / "sacrifice"


class SacrificeClass(TaskClass):
    """One sacrifice task: builds the env from the task's config."""

    def _fields(self) -> tuple[dict, int]:
        fields = copy.deepcopy(self.config)
        decision_every = fields.pop("decision_every", 0.0)
        preset = fields.pop("preset")
        cfg = make_config(preset, **fields)  # validated here, before any env is built
        steps = steps_for(decision_every, cfg.dt) if decision_every else 1
        return {"preset": preset, **fields}, max(1, steps)

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device) -> Callable[[], EnvBase]:
        fields, steps = self._fields()

        def make() -> EnvBase:
            env = SacrificeEnv(batch_size=num_envs, device=device, decision_steps=steps, **fields)
            if seed is not None:
                env.set_seed(seed)
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        # env steps of one episode: every step of the core, or every decision
        return math.ceil(env.config.n_steps / env.decision_steps)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["agents", "action_mask"]
        del spec["state"]
        return spec

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["agents", "observation"]
        del spec["state"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def info_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        return "sacrifice"


class SacrificeTask(Task):
    """The sacrifice tasks; their configs are ``conf/sacrifice/<task>.yaml``."""

    MEANFIELD = None
    PAPER_ABM = None
    CYLINDER10 = None

    @staticmethod
    def associated_class():
        return SacrificeClass

    @staticmethod
    def env_name() -> str:
        return "sacrifice"

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """The task with its config from ``path``, by default the shipped YAML file."""
        path = CONF / f"{self.name.lower()}.yaml" if path is None else Path(path)
        return self.get_task(config=_read_yaml_config(str(path)))


def register() -> None:
    """Add the tasks to BenchMARL's registry (``task=sacrifice/meanfield`` and so on on its
    hydra command line, with this package's ``conf`` folder on hydra's search path)."""
    from benchmarl.environments import task_config_registry

    for task in SacrificeTask:
        task_config_registry[f"sacrifice/{task.name.lower()}"] = task
