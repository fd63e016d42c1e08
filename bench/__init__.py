"""Benchmarks: ``python -m bench [NAME …]`` prints every figure (see README)."""
