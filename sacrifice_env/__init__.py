"""sacrifice_env: self-organized localization in robot swarms as a multi-agent RL environment.

The model is that of Ramshanker, Ko and Nagpal, "Strategic Sacrifice: Self-Organized Robot
Swarm Localization for Inspection Productivity" (arXiv 2411.09493).
"""

from .config import PRESETS, SwarmConfig, make_config
from .core import OBS_DIM, OBS_FIELDS, AgentState, Draws, Simulator, StepResult, SwarmState
from .state import EXTRA_FIELDS, TYPE_FIELDS

__version__ = "0.1.0"

__all__ = [
    "OBS_DIM",
    "OBS_FIELDS",
    "PRESETS",
    "AgentState",
    "Draws",
    "Simulator",
    "StepResult",
    "SwarmConfig",
    "SwarmState",
    "TYPE_FIELDS",
    "EXTRA_FIELDS",
    "make_config",
]


def _register_with_pettingzoo() -> None:
    """Make ``pettingzoo.make("parallel", "sacrifice/sacrifice_v0")`` work where the
    installed PettingZoo has a registry (1.28 and later); direct import works regardless."""
    import pettingzoo

    register = getattr(pettingzoo, "register", None)
    registry = getattr(pettingzoo, "parallel_registry", {})
    if register is None or "sacrifice/sacrifice-v0" in registry:
        return
    register("aec", "sacrifice/sacrifice_v0", entry_point="sacrifice_env.sacrifice_v0:env")
    register("parallel", "sacrifice/sacrifice_v0", entry_point="sacrifice_env.sacrifice_v0:parallel_env")


_register_with_pettingzoo()
