"""Models: the bytes a bounce moves, and the memory estimate checked before a point runs."""
