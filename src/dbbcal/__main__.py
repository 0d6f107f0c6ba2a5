"""``python -m dbbcal`` is the same as the ``dbbcal`` command."""

from dbbcal.cli import main

if __name__ == "__main__":
    main()
