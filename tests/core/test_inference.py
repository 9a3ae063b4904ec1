import subprocess
import sys


def test_the_inference_interface_imports_without_torch():
    # Core is what an external policy or a policy server implements against: no torch needed.
    code = "import sys, selvla.core.inference; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
