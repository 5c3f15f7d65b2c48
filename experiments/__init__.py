"""The paper's experiments, installed as ``qfb_drake.experiments``.

Each module has ``main(argv) -> int``: run one with ``qfb experiment NAME [flags]`` (list them
with ``qfb experiment --list``) or, from a source tree, ``python experiments/NAME.py [flags]``.
"""
