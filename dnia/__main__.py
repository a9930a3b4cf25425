"""``python -m dnia``: the same as the ``dnia`` console script."""

from dnia.cli import main

if __name__ == "__main__":
    main()
