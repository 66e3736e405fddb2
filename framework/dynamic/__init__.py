"""Fully dynamic scenes: rigid motion of groups of faces and lights, the per-frame flow (links,
tree, light and image rebuilt every frame), movies and Figure 7."""
