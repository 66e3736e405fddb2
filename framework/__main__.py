"""``python -m framework`` is the ``linkbench`` command."""

from framework.cli import main

main()
