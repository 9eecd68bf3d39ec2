"""Benchmark suites behind ``workbench bench``; one module per suite, each with ``run(args) -> dict``."""
