"""Helpers shared by the command modules: consoles, list parsing, progress bars, output."""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import sys
from pathlib import Path

import h5py
import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from uavho import settings
from uavho.errors import ConfigError, DataError, Terminated
from uavho.files import name_bytes, probe_folder, strict_json, write_json
from uavho.inputs import open_hdf5
from uavho.interrupts import HANGUP
from uavho.store import resolve_cache_dir


def _usable(name: str, text: str) -> bool:
    """Whether ``COLUMNS`` or ``LINES`` holds a size Rich can read and print in: Rich printed
    nothing at ``COLUMNS=0``, one character per line at 1, and "²" passed its isdigit, then
    int() raised."""
    return (text.isascii() and text.isdigit()
            and int(text) >= (20 if name == "COLUMNS" else 1))


for _name in ("COLUMNS", "LINES"):  # an unusable value is no setting
    if _name in os.environ and not _usable(_name, os.environ[_name]):
        os.environ.pop(_name)


def _width(stream, piped: int | None) -> int | None:
    """The width a console on ``stream`` prints in: None (Rich's choice: ``COLUMNS``, which is
    usable when set, or a terminal's own) for a terminal or with ``COLUMNS``; else ``piped``
    (None: Rich's 80)."""
    if os.environ.get("COLUMNS") or (stream is not None and stream.isatty()):  # (None: closed)
        return None
    return piped


class _Results(Console):
    """The results' console: when its reader goes away (``| head -1``) the rest of what it
    prints is dropped and the command goes on to write its files and exit as it would (Rich's
    own exits 1 at once, silently)."""

    def on_broken_pipe(self) -> None:
        self.quiet = True
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            with contextlib.suppress(OSError, ValueError):
                os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)


#: Results go to stdout; progress and diagnostics to stderr (docs/reliability.md#errors). Piped
#: output gets a wide page so that tables stay one row per line in files and logs.
out = _Results(highlight=False, width=_width(sys.stdout, 160))
err = Console(stderr=True, highlight=False, soft_wrap=True,  # no hard wraps in logs
              width=_width(sys.stderr, None))
_quiet = False
#: set when a command has said how it was interrupted (:func:`exit_interrupted`): the CLI adds
#: its own line only to an interrupt no command explained
explained = False


def exit_interrupted(code: int):
    """Exit with ``code`` (130, 143) after the command said what its interrupt kept."""
    global explained
    explained = True
    raise typer.Exit(code)


@contextlib.contextmanager
def sigterm_as_ctrl_c():
    """SIGTERM stops the command as Ctrl-C does (a sweep keeps every finished run and writes the
    tables; training reports and saves what was learned); it then exits 143
    (:class:`uavho.errors.Terminated`), after Ctrl-C 130. Yields that exit code as a function:
    SIGTERM may also come while the command holds the signals (:mod:`uavho.interrupts`) and be
    handed on when it has written what goes together."""
    came = []

    def on_term(signum, frame):
        came.append(signum)
        stop = Terminated()
        stop.signum = signum
        raise stop

    def unraisable(info):  # a signal that landed in a finaliser (a weakref's callback, a
        if not isinstance(info.exc_value, KeyboardInterrupt):  # __del__), which Python
            hook(info)  # swallows with an "Exception ignored ... Traceback": said below instead

    # SIGHUP: the terminal closed (a sweep started without nohup or tmux) — as SIGTERM, exit 129
    old = {sig: signal.signal(sig, on_term) for sig in (signal.SIGTERM, *HANGUP)}
    hook, sys.unraisablehook = sys.unraisablehook, unraisable
    try:
        yield lambda: 128 + came[0] if came else 130
    except Terminated as exc:  # it escaped the command (Typer would exit 130 for any interrupt)
        sys.stderr.write("uavho: interrupted\n")
        exit_interrupted(128 + exc.signum)
    else:
        if came:  # swallowed by a finaliser: the command ran on to its end; it still exits so
            raise typer.Exit(128 + came[0])  # (the CLI adds "uavho: interrupted")
    finally:  # (the console script ignores them once the command returned: uavho.cli.app.run)
        sys.unraisablehook = hook
        for sig, handler in old.items():
            signal.signal(sig, handler)


def set_quiet(quiet: bool) -> None:
    """``--quiet``: no progress bars and no notes for the rest of this command."""
    global _quiet
    _quiet = bool(quiet)


def note(message: str) -> None:
    """A diagnostic line on stderr (silenced by ``--quiet``)."""
    if not _quiet:
        err.print(message, markup=False)


def say(message: str) -> None:
    """A line on stderr that ``--quiet`` does not silence: what an interrupted command kept and
    what finishes it (the only word on it, as an error's line is)."""
    global explained
    explained = True
    err.print(message, markup=False)


def warn(message: str) -> None:
    """A warning on stderr (silenced by ``--quiet``)."""
    note(f"warning: {message}")


def is_stdout(path) -> bool:
    return path is not None and str(path) == "-"


class _Nowhere:
    def print(self, *args, **kwargs) -> None:
        pass


def table_console(*, json_out: bool, out_path=None):
    """Where a command's table goes: stdout; with ``--json`` nowhere (the JSON replaces it); with
    ``--out -`` stderr, unless ``--quiet``. Refuses ``--json`` with ``--out -`` (two documents
    on one stdout)."""
    if json_out and is_stdout(out_path):
        raise ConfigError("--json and --out - both write to stdout; give one of them (or --out "
                          "FILE with --json)")
    if json_out:
        return _Nowhere()
    if is_stdout(out_path):
        return _Nowhere() if _quiet else err
    return out


def print_json(doc) -> None:
    """``doc`` as strict JSON on stdout (non-finite numbers as null). A reader that went away
    (``| head -c0``) drops it, as for the tables; a full disk behind stdout is said as such."""
    try:
        sys.stdout.write(strict_json(doc) + "\n")
        sys.stdout.flush()
    except BrokenPipeError:
        out.on_broken_pipe()
    except OSError as exc:
        exc.uavho_where = "standard output"  # (the CLI's message names it)
        raise


def write_output(path, doc, what: str = "run record") -> None:
    """Write ``doc`` as JSON to ``path`` (``-``: stdout), atomically for a file."""
    if path is None:
        return
    if is_stdout(path):
        print_json(doc)
        return
    try:
        write_json(path, doc)
    except OSError as exc:
        raise DataError(f"cannot write {what} {str(path)!r}: {exc.strerror or exc}") from None
    note(f"wrote {what} {path}")


def parse_floats(text: str, option: str, *, allow_duplicates: bool = False,
                 example: str = "20,40,80,120") -> list[float]:
    """Parse a comma-separated list of finite numbers, e.g. ``'20,40,80,120'``."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(p == "" for p in parts):
        raise ConfigError(f"{option} {text!r} is not allowed: give a comma-separated list of "
                          f"numbers, e.g. {example}")
    vals = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise ConfigError(f"{option}: {p!r} is not a number (give a comma-separated list of "
                              "numbers)") from None
        if not math.isfinite(v):
            raise ConfigError(f"{option}: {p!r} is not allowed: values must be finite")
        vals.append(v)
    if not allow_duplicates and any(math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
                                    for i, a in enumerate(vals) for b in vals[i + 1:]):
        raise ConfigError(f"{option} {text!r} lists a value twice; give each value once")
    return vals


def parse_seeds(text: str, option: str = "--seeds") -> tuple[int, ...]:
    """``--seeds``: a count N (seeds 0..N-1) or a list of seeds ``0,3,7``; ``5,`` is seed 5.
    Seeds are read as exact integers (never through a float, which would turn
    9007199254740993 into another seed)."""
    text = str(text).strip()
    as_list = "," in text
    parts = [p.strip() for p in (text[:-1] if text.endswith(",") else text).split(",")]
    if not parts or any(not re.fullmatch(r"\d+", p, flags=re.ASCII) for p in parts):
        raise ConfigError(f"{option} {text!r} is not allowed: give a count N (seeds 0..N-1) or a "
                          "list of integers >= 0 such as 0,3,7 (one seed: 5, or --seed 5)")
    vals = [int(p) for p in parts]
    if len(set(vals)) != len(vals):
        raise ConfigError(f"{option} {text!r} lists a value twice; give each value once")
    if not as_list:
        n = settings.SEED_COUNT.check(f"{option} (a count)", vals[0])
        return tuple(range(n))
    return tuple(settings.SEED.check(option, v) for v in vals)


def parse_point(text: str, option: str) -> tuple[float, float]:
    vals = parse_floats(text, option, allow_duplicates=True, example="300,500")
    if len(vals) != 2:
        raise ConfigError(f"{option} {text!r} is not allowed: give x,y in metres, e.g. 300,500")
    return vals[0], vals[1]


@contextlib.contextmanager
def progress_bar(description: str, total: float | None = None, extra: str = "",
                 thread: bool = True):
    """A Rich progress bar on stderr, shown only on a terminal. Yields
    ``update(done, total, info)``. Without ``thread`` it is drawn at each update instead of by
    Rich's refresh thread (10 times a second): a sweep forks its workers only from a process
    that runs no other thread."""
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TimeRemainingColumn(), TextColumn("{task.fields[info]}")]
    with Progress(*columns, console=err, disable=_quiet or not err.is_terminal,
                  transient=False, auto_refresh=thread) as prog:
        task = prog.add_task(description, total=total, info=extra)

        def update(done: float, total_now: float | None = None, info: str | None = None) -> None:
            kw = {"completed": done}
            if total_now is not None:
                kw["total"] = total_now
            if info is not None:
                kw["info"] = info
            prog.update(task, **kw, refresh=not thread)

        yield update


def check_writable_file(path: Path, option: str = "--out", stdout_ok: bool = True,
                        kind: str | None = None, hdf5_format: str | None = None) -> Path:
    """Fail early (before any work) if ``path`` cannot be written (``-``: stdout, for the JSON
    outputs that allow it), or holds a file of another kind that it would destroy (``kind``:
    what the output is; default an HDF5 file without ``stdout_ok``, else a JSON record). An HDF5
    output of ``hdf5_format`` (the ``format`` attribute it writes) replaces only an HDF5 file of
    that format: not a heatmap with a Q-table, nor another program's HDF5 data."""
    if path is None or (stdout_ok and is_stdout(path)):
        return path
    if is_stdout(path):
        raise ConfigError(f"{option} - is not allowed: this output is an HDF5 file, not text for "
                          "stdout; give a file name")
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if name_bytes(path.name, option) > 255:
        raise ConfigError(f"{option}: the file name is {name_bytes(path.name, option)} bytes "
                          "long; a file name may have at most 255")
    if path.is_symlink() or (path.exists() and not path.is_file()):
        kind = "a directory" if path.is_dir() and not path.is_symlink() else (
            "a symbolic link" if path.is_symlink() else "not a regular file")
        raise ConfigError(f"{option} {str(path)!r} is {kind}; give the name of a regular file "
                          "(it is replaced as a whole)")
    other = _other_kind(path, binary=not stdout_ok) or _other_format(path, hdf5_format)
    if other:
        kind = kind or ("an HDF5 file" if not stdout_ok else "a JSON record")
        raise ConfigError(f"{option} {str(path)!r} is {other}, and this output is {kind}: "
                          "writing it would destroy that file; give another name, or remove "
                          "the file first")
    if not parent.is_dir():
        what = "is a file, not a folder" if parent.exists() else "does not exist"
        raise ConfigError(f"{option} {str(path)!r}: {str(parent)!r} {what}")
    try:  # the file is written next to itself, then renamed: the folder must take new files
        probe_folder(parent)
    except OSError as exc:
        raise ConfigError(f"{option} {str(path)!r}: cannot write in folder {str(parent)!r} "
                          f"({exc.strerror or exc})") from None
    return path


#: the first bytes of every HDF5 file (heatmaps, Q-tables)
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _other_kind(path: Path, binary: bool) -> str | None:
    """What an existing, non-empty ``path`` holds that an output of the other kind would destroy:
    an HDF5 file (a heatmap, a Q-table) under a JSON output, or any other file under an HDF5
    output (``binary``); None when the file is absent, empty or of the output's own kind."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:  # absent (or unreadable: the write will say so)
        return None
    if not head:
        return None
    hdf5 = head == HDF5_SIGNATURE
    if binary:
        return None if hdf5 else "a file that is not HDF5"
    return "an HDF5 file (a heatmap or a Q-table?)" if hdf5 else None


#: what the ``format`` attribute of uavho's HDF5 files names (the modules' FORMAT constants:
#: tests/test_app.py checks that they agree; imported here they would load the learner)
HDF5_FORMATS = {"uavho.heatmap": "a uavho heatmap", "uavho.qtable": "a uavho Q-table",
                "uavho.sweep-runs": "a sweep's runs.h5"}


def _other_format(path: Path, fmt: str | None) -> str | None:
    """What an existing HDF5 ``path`` holds when it is not a file of format ``fmt`` (None: it is,
    or it is absent, empty or not HDF5 — :func:`_other_kind` speaks of those). Only a scalar
    text ``format`` of a few bytes is read: an untrusted file's attribute may be anything."""
    if fmt is None or not h5py.is_hdf5(path):
        return None
    try:
        with open_hdf5(path, f"{path}") as f:
            found = None
            if "format" in f.attrs:
                aid = f.attrs.get_id("format")
                if aid.shape == () and aid.get_storage_size() <= 256:
                    found = f.attrs["format"]
    except DataError:
        return "an HDF5 file uavho cannot read"
    if isinstance(found, bytes):
        found = found.decode(errors="replace")
    if not isinstance(found, str):
        return "an HDF5 file of another program"
    if found == fmt:
        return None
    return HDF5_FORMATS.get(found, "an HDF5 file of another program")


def _same_file(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return False


def check_not_input(path, option: str, inputs: dict, cache_dir=None) -> None:
    """Refuse, before any work, an output ``path`` that is one of the command's inputs
    (``inputs``: option -> path or None; compared by resolved path and by inode, so a hard link
    or a symlink to an input is caught too; scenario presets given by name are not files), or
    that lies in the heatmap cache folder (``cache_dir``, default the environment's), whose maps
    are inputs of every command: a file written there could replace one."""
    if path is None or is_stdout(path):
        return
    for opt, given in inputs.items():
        if given is None or (opt == "--scenario" and not str(given).endswith(".toml")):
            continue
        if _same_file(Path(path), Path(given)):
            raise ConfigError(f"{option} {str(path)!r} is the command's input {opt}; writing it "
                              "would destroy the input: give another name")
    folder = resolve_cache_dir(cache_dir)
    try:
        inside = Path(folder).resolve() in Path(path).resolve().parents
    except (OSError, RuntimeError):  # a symlink loop: the writability check says so
        return
    if inside:
        raise ConfigError(f"{option} {str(path)!r} is inside the heatmap cache {str(folder)!r}, "
                          "which holds the maps uavho builds and reads (a file written there "
                          "could replace one): give a file elsewhere")
