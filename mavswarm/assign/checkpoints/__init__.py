"""Trained checkpoints shipped with the package: ``NAME.pt`` (network config and weights) and
``NAME.json`` (training configuration, measured training wall time, validation curve), loaded
with :func:`mavswarm.assign.solvers.load_policy` through :mod:`importlib.resources`."""
