"""The ``scorelm`` command.

scorelm info                                 radar constants, token layout, parameter counts
scorelm simulate --profile quick --seed 0 --out runs/campaign [--store-iq]
scorelm extract --input runs/campaign --out runs/tokens
scorelm summary --tokens runs/tokens [--figures DIR]
scorelm evaluate --methods score --tokens runs/tokens --out runs/eval --profile quick --seeds 0
scorelm report --run runs/eval
scorelm sessions --tokens runs/tokens --run runs/eval --out runs/sessions
scorelm severity --tokens runs/tokens --run runs/eval --out runs/severity
scorelm geometry --tokens runs/tokens --run runs/eval --out runs/geometry
scorelm scaling --tokens runs/tokens --run runs/eval --out runs/scaling
scorelm compound --tokens runs/tokens --run runs/eval --out runs/compound
scorelm antennas --input runs/campaign --out runs/antennas
scorelm train --recordings runs/tokens --out bundle
scorelm diagnose --bundle bundle INPUT [--json]
scorelm lm info | lm evaluate ...
scorelm ask --bundle bundle INPUT "question"
scorelm demo --profile quick --out runs/demo

The commands live in one module per area (``common`` holds the application objects): ``data``,
``evaluation``, ``studies``, ``bundle``, ``language`` and ``demo``; importing this package registers them all.
"""
from __future__ import annotations

from .common import app, lm_app
from . import data, evaluation, studies, bundle, language, demo  # isort: skip (the order --help lists them in)


#: the modules whose import registered their commands on ``app``, in the order ``--help`` lists them
COMMAND_MODULES = (data, evaluation, studies, bundle, language, demo)

__all__ = ["app", "lm_app", "main"]


def main() -> None:  # pragma: no cover
    app()

