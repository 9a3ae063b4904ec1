"""SelVLA: task-aware sensor selection for multimodal Vision-Language-Action policies.

Parts, each one package, data flowing left to right (a part imports only parts to its left,
plus `selvla.core`): sim → data → labeling → model → train → eval → study.

Importing the package registers the work cell's Gymnasium ids (`selvla/BatterySorting-v0`, ...),
as gym-aloha and gym-pusht do. The entry point is a string, so MuJoCo loads only when an env is
made, and `selvla --help` stays quick.
"""

import gymnasium

from selvla.core.constants import ENV_IDS

__version__ = "0.1.0"

for _task, _env_id in ENV_IDS.items():
    if _env_id not in gymnasium.registry:
        gymnasium.register(
            id=_env_id,
            entry_point="selvla.sim.env:WorkCellEnv",
            kwargs={"task": _task},
            disable_env_checker=True,
        )
