"""Measuring one point: link creation and light, repetitions, one-call runs, the machine's
state and environment, kernel profiles."""
