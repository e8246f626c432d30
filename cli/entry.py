"""The console script ``uavho``: loads the command line inside a guard of its own, so that a
Ctrl-C in the first fraction of a second (while Typer and the command modules import) is one
line and exit code 130, not a traceback from whatever module was importing."""

from __future__ import annotations

import importlib
import sys


def run() -> None:
    """Console-script entry point (:func:`uavho.cli.app.run` once it is loaded)."""
    try:
        app = importlib.import_module("uavho.cli.app")
    except KeyboardInterrupt:
        sys.stderr.write("uavho: interrupted\n")
        raise SystemExit(130) from None
    app.run()
