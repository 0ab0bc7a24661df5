"""Benchmarks of the gridnav environments (run as modules, e.g. ``python -m benchmarks.env_speed``)."""
