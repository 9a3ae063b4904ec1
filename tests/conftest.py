"""What every test shares: one thread, headless MuJoCo, and the folder of `synthetic`.

pytest imports this file before any test module and before the per-directory conftests, so these
settings hold wherever a run starts. One thread, because the machines that run the suite share
two cores between several runs. The environment is set before this file imports torch, and the
subprocesses that tests start inherit it. This folder has no `__init__.py`, so pytest puts it on
`sys.path`: tests import the shared factory as `from synthetic import make_episode`.
"""

import os

os.environ["OMP_NUM_THREADS"] = "1"
os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering unless the caller chose another

import torch  # after OMP_NUM_THREADS is set

torch.set_num_threads(1)
