"""Ctrl-C and SIGTERM held off where work must not be cut short (writing a record and the files
that go with it, a jitted call), and handed on when it is done."""

from __future__ import annotations

import contextlib
import signal
import threading


class Held:
    """The signals that came while :func:`held` held them."""

    def __init__(self):
        self.caught: list[int] = []
        self.handlers: dict = {}  # the handler each held signal was taken from

    def note(self, signum, frame) -> None:
        self.caught.append(signum)

    def replay(self) -> None:
        """Hand each signal that came, once, to the handler it was held from (Python's SIGINT
        handler raises KeyboardInterrupt; so does the CLI's SIGTERM handler, which notes that it
        was SIGTERM); KeyboardInterrupt if any came and no handler raised."""
        for sig in dict.fromkeys(self.caught):
            self.handlers[sig](sig, None)
        if self.caught:
            raise KeyboardInterrupt


@contextlib.contextmanager
def deferred():
    """:func:`held`, then the Ctrl-C or SIGTERM that came meanwhile raised as
    KeyboardInterrupt once the block is done (around jitted calls, which a KeyboardInterrupt
    inside would turn into a SystemError, lose in Numba's callbacks, or crash)."""
    with held() as h:
        try:
            yield
        except BaseException:
            # the block raised (a nested hold's KeyboardInterrupt, an error): a signal that
            # came meanwhile is still handed on, and wins — its handler notes SIGTERM as such
            if h.caught:
                h.replay()
            raise
    h.replay()


@contextlib.contextmanager
def held():
    """Within the block, Ctrl-C and SIGTERM only note that they came (``held.caught``): for what
    must not be cut short (recording a run, writing the tables). Only signals handled by Python
    code are held (SIGTERM's default action still ends the process), and only in the main
    thread, the one Python runs signal handlers in."""
    h = Held()
    if threading.current_thread() is not threading.main_thread():
        yield h
        return
    old = h.handlers
    _ACTIVE.append(h)
    try:
        for sig in (signal.SIGINT, signal.SIGTERM, *HANGUP):
            if callable(signal.getsignal(sig)):
                old[sig] = signal.signal(sig, h.note)
        yield h
    finally:
        _ACTIVE.remove(h)
        for sig, handler in old.items():
            signal.signal(sig, handler)


#: The holds in force (the main thread's, innermost last).
_ACTIVE: list[Held] = []
#: SIGHUP where there is one (a closed terminal: the CLI stops on it as on SIGTERM)
HANGUP = (signal.SIGHUP,) if hasattr(signal, "SIGHUP") else ()


def pending() -> bool:
    """Whether a Ctrl-C or SIGTERM came while a hold in force (this one's or an enclosing one's)
    held it: long Python work inside a hold (a city raster of millions of lots, the builder's row
    blocks) checks it to stop early instead of finishing what the user stopped."""
    return any(h.caught for h in _ACTIVE)
