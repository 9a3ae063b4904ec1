"""SelVLA: task-aware sensor selection for multimodal Vision-Language-Action policies.

Parts, each one package, data flowing left to right (a part imports only parts to its left,
plus `selvla.core`): sim → data → labeling → model → train → eval.
"""

__version__ = "0.1.0"
