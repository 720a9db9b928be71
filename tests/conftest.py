"""Shared test settings: the hypothesis profiles, and torch on one thread (as train_toy.py)."""

import os

import torch
from hypothesis import HealthCheck, settings

# CI: derandomized (the same examples every run), no per-example deadline (2 shared cores),
# bounded examples so the whole suite stays within its 90 s budget.
settings.register_profile(
    "ci", derandomize=True, deadline=None, max_examples=40,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=200)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

torch.set_num_threads(1)  # as train_toy.py: one thread per process keeps a busy core from stalling the suite
