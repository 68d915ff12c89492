"""The paper's two scenarios as scenario files (``highway.toml``, ``overtaking.toml``).

Read them with :func:`rapq_verify.scenario_files.load` (``load("highway")``); the format
is described in :mod:`rapq_verify.scenario_files`.
"""
