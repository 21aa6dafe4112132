"""Shared test fixtures. Tests run on CPU at tiny shapes."""
import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
