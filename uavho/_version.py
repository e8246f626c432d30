"""The version of uavho (a leaf: every module may import it).

The one place the version is written: ``pyproject.toml`` reads it from here when it builds the
package (``[tool.setuptools.dynamic]``), so it needs no lookup in the installed metadata (about
50 ms at every start of the command line)."""

__version__ = "0.2.0"
