"""``python -m hoitrack_cli``: the same as the ``hoitrack`` command."""

from .cli import main

if __name__ == "__main__":
    main()
