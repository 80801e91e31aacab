"""``python -m tshc``: the command line of :mod:`tshc.cli`."""

from tshc.cli import main

if __name__ == "__main__":
    main()
