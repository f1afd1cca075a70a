"""Benchmarks that the `teleseg bench` command runs (scripts under bench/ wrap them)."""
