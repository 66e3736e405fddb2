"""The algorithm's flow: link creation and light transport in the paper's order of stages, each
timed, and the capacity planning that fast paths use. Built on ``framework.core`` only."""
