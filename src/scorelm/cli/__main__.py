"""``python -m scorelm.cli``: the ``scorelm`` command."""
from . import main


if __name__ == "__main__":          # not on a plain import (pkgutil.walk_packages imports every module)
    main()
