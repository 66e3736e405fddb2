"""The correctness gates: comparisons with the reference, near-ties of the oracle, the
reference cache, ``linkbench check``."""
