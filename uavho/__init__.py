"""uavho: cargo-UAV trajectory planning and cell association over terrestrial LTE networks.

Reproduces, and goes beyond, Cherif, Jaafar, Yanikomeroglu, Yongacoglu, "RL-Based Cargo-UAV
Trajectory Planning and Cell Association for Minimum Handoffs, Disconnectivity, and Energy
Consumption". The library never prints and does not import typer or rich.
"""

from ._version import __version__
from .errors import ConfigError, DataError, UavhoError

__all__ = ["__version__", "UavhoError", "ConfigError", "DataError"]
