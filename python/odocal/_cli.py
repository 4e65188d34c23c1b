"""The ``odocal`` command of the Python package: odocal's command line, run in this process."""

import sys

from ._odocal import main as _main


def main() -> None:
    sys.exit(_main())


if __name__ == "__main__":
    main()
