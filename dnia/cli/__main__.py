"""``python -m dnia.cli``: the same as the ``dnia`` console script."""

from dnia.cli import main

main()
