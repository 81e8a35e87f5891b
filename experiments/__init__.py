"""Research scripts: the measurements behind docs/nash.md, docs/surrogate.md and docs/rl.md.

Each runs from the repository root as ``python -m experiments.NAME --help``.
"""
