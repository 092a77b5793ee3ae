"""Geometry on the accelerator: hand and scene distances, the IBS sampler, and Q1 (pure JAX)."""
