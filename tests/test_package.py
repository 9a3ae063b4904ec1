"""`import selvla`: registers the work cell's Gymnasium ids without loading MuJoCo."""

import subprocess
import sys

from selvla.core.constants import ENV_IDS


def run_python(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_importing_selvla_registers_every_task_lazily():
    out = run_python(
        "import sys, gymnasium, selvla\n"
        "print(sorted(i for i in gymnasium.registry if i.startswith('selvla/')))\n"
        "print('mujoco' in sys.modules)\n"
    )
    ids, mujoco_loaded = out.splitlines()
    assert ids == str(sorted(ENV_IDS.values()))
    assert mujoco_loaded == "False"


def test_gymnasium_make_builds_the_env_after_import_selvla():
    out = run_python(
        "import selvla, gymnasium\n"
        "env = gymnasium.make('selvla/BatterySorting-v0', image_size=32)\n"
        "obs, info = env.reset(seed=0)\n"
        "print(env.unwrapped.task_spec.name, sorted(obs))\n"
        "env.close()\n"
    )
    assert out.split()[0] == "battery_sorting"
