"""The OpenCL backend's device code: OpenCL C sources (``*.cl``, named for the module each
serves, with ``common.cl``, ``patch.cl``, ``ray.cl`` and ``atomics.cl`` shared), the program
build and cache (``programs``), and the exclusive scan several stages share (``scan``)."""
