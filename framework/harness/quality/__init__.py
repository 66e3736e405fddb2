"""Image quality beside speed: the quality points, their metrics, the path-traced reference."""
