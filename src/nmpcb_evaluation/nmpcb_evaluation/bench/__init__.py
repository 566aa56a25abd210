"""Benchmarks behind `nmpcb bench`: each module has run_bench(quick) -> list of row dicts."""
