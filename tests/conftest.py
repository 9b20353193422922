"""Shared test settings: hypothesis without an on-disk example database or deadlines (no timing asserts)."""

from hypothesis import settings

settings.register_profile("sim", database=None, deadline=None, max_examples=100)
settings.load_profile("sim")
