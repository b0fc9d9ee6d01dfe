"""``python -m handctl.cli``: the ``handctl`` command."""

from handctl.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
