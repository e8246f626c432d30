"""The errors uavho raises for user mistakes and bad data.

The CLI turns a :class:`UavhoError` into one line on stderr and exit code 1; any other exception is
a bug and keeps its traceback.
"""


class UavhoError(Exception):
    """Base class: a problem the user can fix (the message says how)."""


class ConfigError(UavhoError, ValueError):
    """A setting, option or scenario field has a value that is not allowed."""


class ScenarioError(ConfigError):
    """A scenario file or dict has a field that is not allowed (the message names the TOML key)."""


class DataError(UavhoError):
    """A file (cache, heatmap, sweep record) is missing, corrupt or of the wrong kind."""


class CacheError(DataError):
    """The heatmap cache cannot be used (unreadable, unwritable, damaged)."""


class ClusterError(UavhoError):
    """The Dask cluster cannot run the sweep: the address is no Dask scheduler, it has had no
    workers for too long, or it was lost (the message says what was kept)."""


class BackendError(UavhoError):
    """An optional computation backend cannot run: Sionna RT is not installed, or its CPU backend
    lacks a recent enough LLVM (the message says what to install)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP: the terminal closed), raised as a KeyboardInterrupt where a command
    stops on it as on Ctrl-C (a sweep keeps its finished runs and writes its tables); the CLI then
    exits 128 + the signal's number (143, 129), as a shell reports a process that signal ended,
    instead of Ctrl-C's 130."""

    signum = 15  #: the signal (SIGTERM unless set)
