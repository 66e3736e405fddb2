"""Sweeps on a Ray cluster: the driver, which node runs which point next, a worker's task."""
