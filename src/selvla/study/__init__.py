"""The study: the parts run end to end, at the top of the stack beside `selvla.demo`.

Owns the resumable stage pipeline (`pipeline`: collect → label → train → evaluate → probe, one
marker per stage), the paper's Table I study (`table1`: budgets, presets, the order of the
stages) and its report (`report`: the markdown table, the long-horizon figure, results/).
Orchestrates sim, data, labeling, model, train and eval only through their library entry
points, so it may import every part; no part imports it: only the demo, the CLI and the
benchmarks do.
"""

from selvla.study.pipeline import Pipeline, PipelineConfig
from selvla.study.table1 import run_table1

__all__ = ["Pipeline", "PipelineConfig", "run_table1"]
