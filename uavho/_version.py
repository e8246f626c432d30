"""The installed version of uavho (a leaf: every module may import it)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("uavho")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0.0.0+src"
