"""``python -m scorelm.cli``: the ``scorelm`` command."""
from . import main

main()
