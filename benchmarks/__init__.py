"""Benchmarks: each prints its figure as a ratio against a baseline measured in the same run.

Run them with ``oc-drake bench <name> [--json]``; see ``benchmarks/README.md``.
"""
