"""The harness: scenarios, the sweep, measurement and repetitions, the correctness gates, results
on disk, the environment record, and the traffic and memory models."""
