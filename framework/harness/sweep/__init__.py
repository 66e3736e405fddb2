"""The sweep: scenario files, the resolved scenario, the runner, animated scenario files."""
