"""First-party backends. Each is a package registered under the ``linkbench.backends`` entry
point group; import them through ``framework.registry``, never directly by name."""
