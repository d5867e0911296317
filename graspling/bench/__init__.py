"""Benchmarks: each module has main(argv) printing {"figures": ...} with --json."""
