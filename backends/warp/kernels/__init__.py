"""Warp device code of this backend, one module per stage module it serves (``kernels.refine``
for ``refine``, ``kernels.light`` for ``light`` ...); the ``wp.func`` patch geometry they share
is ``backends.warp.patch``. Each module is one Warp module, loaded by ``device.prepare``."""
