"""The harness, one subpackage per feature: ``sweep`` (scenarios and the sweep), ``cluster`` (the
sweep on Ray), ``measure`` (a point's measurement, repetitions, the environment record),
``gate`` (the correctness gates against the reference), ``results`` (files on disk and their
typed reading), ``quality`` (images against a path tracer), ``models`` (traffic and memory)."""
