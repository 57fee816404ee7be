"""Benchmarks and diagnostics: every ``nodtamp bench ...``, the ``nodtamp demo`` showcase, the layer check.

Benches read ground truth (meshes, poses, semantic frames) to score what the planner did from point clouds.
Nothing in the library imports this package; only the command line does.
"""
