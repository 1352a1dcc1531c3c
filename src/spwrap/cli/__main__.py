"""``python -m spwrap.cli``: the ``spwrap`` command."""

from spwrap.cli.root import main

main()
