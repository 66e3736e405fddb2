"""First-party backends. Each is a package registered under the ``linkbench.backends`` entry
point group; import them through ``framework.core.registry``, never directly by name."""
