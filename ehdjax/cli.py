"""The ``ehdjax`` command (``ehdjax simulate | sweep | response``): see ``ehdjax._commands``."""

from ._commands.main import main as main

if __name__ == "__main__":
    import sys

    sys.exit(main())
