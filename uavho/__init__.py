"""uavho: cargo-UAV trajectory planning and cell association over terrestrial LTE networks.

Reproduces, and goes beyond, Cherif, Jaafar, Yanikomeroglu, Yongacoglu, "RL-Based Cargo-UAV
Trajectory Planning and Cell Association for Minimum Handoffs, Disconnectivity, and Energy
Consumption". The library never prints and does not import typer or rich.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("uavho")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0+src"

from .errors import ConfigError, DataError, UavhoError  # noqa: E402

__all__ = ["__version__", "UavhoError", "ConfigError", "DataError"]
