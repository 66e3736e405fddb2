"""``python -m framework`` is the ``linkbench`` command."""

from framework.cli.app import main

main()
