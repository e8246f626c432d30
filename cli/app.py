"""The ``uavho`` command line: a thin Typer app.

Commands only parse, call the library and render. A :class:`uavho.errors.UavhoError` or a usage
mistake becomes one line on stderr and a non-zero exit; anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

import codecs
import contextlib
import difflib
import errno
import importlib
import os
import re
import signal
import sys

import typer
from typer.core import TyperGroup

from uavho import __version__
from uavho.cli.names import FAR_TOO_LARGE, NOT_A_COUNT, NOT_A_SEED, OPTION_OF
from uavho.errors import ScenarioError, Terminated, UavhoError
from uavho.interrupts import HANGUP
from uavho.numbers import FLOAT_TEXT

#: (name, "module:function" of uavho.cli, one-line summary for the command list: whole
#: sentences, never cut). A command's module is imported only when that command runs or shows its
#: help, so ``uavho --help`` does not load Numba and the kernels.
COMMANDS = [
    ("build-heatmap", "heatmap:build_heatmap", "Build and cache the radio maps of a scenario."),
    ("plan", "plan:plan", "Plan with a baseline or the exact optimum on one map."),
    ("train", "train:train", "Train the Q-learning agent on one map."),
    ("rollout", "train:rollout", "Replay a saved Q-table greedily."),
    ("sweep", "sweep:sweep", "Run a grid of altitudes, thresholds and weights."),
    ("report", "report:report", "Draw the figures and report.md of a sweep."),
    ("import-heatmap", "interop:import_heatmap", "Import your own RSRP data as a heatmap."),
    ("layout", "network:layout", "Write a scenario of N sites at a given inter-site distance."),
    ("calibrate", "network:calibrate", "Scan transmit power and tilt against coverage targets."),
]




#: text options that hold a name, an address or a path (file or "-"), as path-typed ones do
_TEXT_OPTIONS = frozenset({"scenario", "scene", "out_file", "dataset", "name", "scheduler"})


def _scan(group, argv: list[str]):
    """(option name, its parameter, value) for every option value that ``argv`` gives to its
    command, and (None, None, token) for every positional argument; flags give none."""
    if not argv or argv[0].startswith("-"):
        return
    command = group.get_command(None, argv[0])
    if command is None:
        return
    options = {}
    for param in command.params:
        if param.param_type_name == "option":
            for name in (*param.opts, *getattr(param, "secondary_opts", ())):
                options[name] = param
    rest, i = argv[1:], 0
    while i < len(rest):
        token = rest[i]
        i += 1
        if token == "--":  # the rest are positional
            for token in rest[i:]:
                yield None, None, token
            return
        if not token.startswith("-") or token == "-":
            yield None, None, token
            continue
        name, eq, value = token.partition("=")
        param = options.get(name)
        if param is None or param.is_flag:
            continue
        if not eq:
            if i >= len(rest):
                return
            value, i = rest[i], i + 1
        yield name, param, value


def _is_path(param) -> bool:
    kind = param.bare_type() if callable(getattr(param, "bare_type", None)) else None
    kind = kind if isinstance(kind, str) else getattr(kind, "__name__", "")  # 'Path' or Path
    return "Path" in kind


def option_values(group, argv: list[str]) -> list[tuple[str, str]]:
    """The values that ``argv`` gives to its command's options, except to options that take a
    path or a name: ``uavho report 2024_12`` and ``--out 2024_12`` are folders, not numbers.
    Positional arguments (uavho's are paths) and flags give none. (option, value) pairs."""
    return [(name, value) for name, param, value in _scan(group, argv)
            if param is not None and not _is_path(param) and param.name not in _TEXT_OPTIONS]


def empty_path(group, argv: list[str]) -> str | None:
    """The option (or "a path argument") that ``argv`` gives an empty path: Click reads ``''``
    as the current folder, so ``uavho report ''`` would read, and ``--out ''`` write, there."""
    command = group.get_command(None, argv[0]) if argv else None
    arguments = [p for p in getattr(command, "params", ()) if p.param_type_name == "argument"]
    n = 0
    for name, param, value in _scan(group, argv):
        if name is None:  # the n-th positional argument
            param, n = (arguments[n] if n < len(arguments) else None), n + 1
            name = (param.metavar or param.name.upper()) if param is not None else None
        if value.strip() == "" and param is not None and _is_path(param):
            return name
    return None


def odd_number(values: list[tuple[str, str]]) -> tuple[str, str] | None:
    """The first (option, value) whose value Python's ``float`` reads as a number but that is not
    one as written in ASCII (``4_0``, Arabic-Indic or full-width digits): no user means those as
    numbers, and the options would silently take them."""
    for option, value in values:
        for part in value.split(","):
            try:
                float(part)
            except ValueError:
                continue
            if not FLOAT_TEXT.fullmatch(part.strip()):
                return option, part
    return None


def repeated_option(group, argv: list[str]) -> str | None:
    """The message for the first option that ``argv`` gives its command more than once though
    it takes one value (Click would keep the last one without a word: ``sweep --threshold -70
    --threshold -75`` would sweep -75 dBm alone), or None."""
    given: dict[str, tuple[object, list[str], list[str]]] = {}
    for name, param, value in _scan(group, argv):
        if param is not None and not param.multiple:
            _, names, values = given.setdefault(param.name, (param, [], []))
            values.append(value)
            if name not in names:
                names.append(name)
    for param, names, values in given.values():
        if len(values) < 2:
            continue
        name = " / ".join(names)  # (--h 40 --altitudes 80: one option, two of its names)
        shown = ", ".join(repr(v) for v in values[:4]) + (", ..." if len(values) > 4 else "")
        if "comma-separated" in (param.help or ""):  # a list, as its help says
            return (f"{name} is given {len(values)} times ({shown}); it is read once: give its "
                    f"values as one comma-separated list, e.g. {names[0]} {','.join(values[:4])}")
        return f"{name} is given {len(values)} times ({shown}); give it once"
    return None


class LazyGroup(TyperGroup):
    """The command group: lists the commands from :data:`COMMANDS` and builds each one (importing
    its module) only when it is needed."""

    _loaded: dict = {}

    def list_commands(self, ctx) -> list[str]:
        return [name for name, _, _ in COMMANDS]

    def get_command(self, ctx, name: str):
        if name not in self._loaded:
            target = {n: t for n, t, _ in COMMANDS}.get(name)
            if target is None:
                return None
            module, function = target.split(":")
            one = typer.Typer(add_completion=False, pretty_exceptions_enable=False,
                              rich_markup_mode=None)
            short = {n: h for n, _, h in COMMANDS}[name]
            fn = getattr(importlib.import_module(f"uavho.cli.{module}"), function)
            one.command(name, short_help=short)(fn)
            self._loaded[name] = typer.main.get_command(one)
        return self._loaded[name]

    def format_commands(self, ctx, formatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl([(name, short) for name, _, short in COMMANDS])


app = typer.Typer(
    name="uavho",
    help="Cargo-UAV trajectory planning and cell association over LTE: radio maps, Q-learning, "
         "baselines and the exact optimum.",
    cls=LazyGroup,
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


@app.callback(invoke_without_command=True)
def _root(version: bool = typer.Option(False, "--version", help="Print the version and exit.",
                                       is_eager=True)) -> None:
    if version:
        typer.echo(__version__)
        raise typer.Exit(0)


#: A scenario's layout keys that scene options set (``--isd 30`` is ``layout.isd_m = 30``).
_LAYOUT_OPTION = {"layout.isd_m": "--isd", "layout.lattice": "--lattice",
                  "layout.rooftops": "--rooftops"}


def user_message(exc: UavhoError, argv: list[str] | None = None) -> str:
    """The library's message with its setting names shown as the CLI's options."""
    msg = str(exc)
    if isinstance(exc, ScenarioError):  # names TOML keys (scenario.step_m), not options,
        for key, option in _LAYOUT_OPTION.items():  # unless an option set the key
            if msg.startswith(key) and any(a == option or a.startswith(option + "=")
                                           for a in argv or ()):
                return option + msg[len(key):]
        return msg
    msg, damaged, fields = msg.partition(" is damaged (")  # a file's fields are no options
    for setting, option in OPTION_OF.items():
        if "_" in setting:  # top_k, altitude_m: unambiguous anywhere in the text
            msg = re.sub(rf"(?<![\w.-]){setting}(?![\w-])", option, msg)
        else:  # plain words (seed, weights): only as the subject, after "set" / "use", or
            # as an item of a list of differences, "(seeds: ...; episodes: ...)"
            msg = re.sub(rf"(?:^|(?<=set )|(?<=use )){setting}(?= =|:| )", option, msg)
            msg = re.sub(rf"(?:(?<=\()|(?<=; )){setting}(?=: )", option, msg)
    return msg + damaged + fields


def usage_message(exc: typer.TyperException, argv: list[str] | None = None) -> str:
    """One line for a usage mistake; an unknown option suggests the near options of its command."""
    ctx = getattr(exc, "ctx", None)
    where = ctx.command_path if ctx is not None else "uavho"
    if where == "uavho" and argv and argv[0] in {name for name, _, _ in COMMANDS}:
        where = f"uavho {argv[0]}"  # a mistake parsing the command's own options
    if type(exc).__name__ == "NoSuchOption" and ctx is not None:
        names = [n for p in ctx.command.params for n in getattr(p, "opts", [])
                 if n.startswith("--") and n != "--help"]
        given = exc.option_name.lstrip("-")
        bare = {n[2:]: n for n in names}  # compare without the dashes every option shares
        near = [bare[b] for b in difflib.get_close_matches(given, list(bare), n=3, cutoff=0.6)]
        near += [n for n in names if n[2:].startswith(given) and n not in near]
        hint = f"; did you mean {', '.join(near[:3])}?" if near else ""
        return f"no such option: {exc.option_name}{hint} (see {where} --help)"
    msg = " ".join(exc.format_message().split()).replace("Value error, ", "")
    kind = _NOT_A.get(getattr(exc, "message", "").split(",")[0])
    param = getattr(exc, "param", None)
    if kind is not None and param is not None:  # say what was given and what is, not pydantic's
        given = _given(param.opts, argv or [])
        shown = f" {given!r}" if given is not None else ""
        if given is not None and re.fullmatch(r"[+-]?\d{1,3}(,\d{3})+", given.strip()):
            return (f"{param.opts[0]}{shown} is not {kind.split(':')[0]}: write it without "
                    "separators, e.g. "
                    f"{given.strip().replace(',', '')} (see {where} --help)")
        if given is not None and "," in given:  # a list where one value goes
            lists = ("; to compare several, run uavho sweep (--altitudes, --thresholds, "
                     "--weights, --seeds)") if where != "uavho sweep" else ""
            return (f"{param.opts[0]}{shown} is a list: {param.opts[0]} takes one value{lists} "
                    f"(see {where} --help)")
        return (f"{param.opts[0]}{shown} is not {kind} (see {where} --help)")
    return f"{msg} (see {where} --help)"


#: pydantic's words for a value of the wrong form, and what uavho says instead
_NOT_A = {"Input should be a valid integer": "a whole number: write it in digits, e.g. 3 or 300000",
          "Input should be a valid number": "a number: write it in ASCII, e.g. 40, -65.5 or 1e-7",
          NOT_A_COUNT: "a whole number: write it in ASCII, e.g. 3, 300000 or 3e5",
          NOT_A_SEED: "a whole number: write it in digits, e.g. 3 or 300000",
          FAR_TOO_LARGE: "a number this command can hold: it is far too large"}


def _given(opts, argv: list[str]) -> str | None:
    """The value ``argv`` gives to the option named ``opts`` (its last one)."""
    found = None
    for i, token in enumerate(argv):
        name, eq, value = token.partition("=")
        if name in opts:
            found = value if eq else (argv[i + 1] if i + 1 < len(argv) else None)
    return found


#: OS errors that are the machine's state rather than a bug: one line, never a traceback.
SYSTEM_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                           errno.ENAMETOOLONG, errno.EMFILE, errno.ENFILE, errno.EIO})


#: what a character no stream's encoding holds is written as (an ASCII terminal, a C locale)
_PLAIN = {"±": "+/-", "–": "-", "—": "--", "−": "-", "×": "x", "…": "...", "≤": "<=", "≥": ">=",
          "→": "->", "·": "*", "°": " deg", "²": "^2", "³": "^3", "√": "sqrt", "≈": "~"}


def _plain(exc: UnicodeError):
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    text = exc.object[exc.start:exc.end]
    if all("\udc80" <= c <= "\udcff" for c in text):  # a name's bytes under an ASCII locale
        return bytes(ord(c) - 0xDC00 for c in text), exc.end
    return "".join(_PLAIN.get(c, "?") for c in text), exc.end


codecs.register_error("uavho-plain", _plain)


def _usable_streams() -> None:
    """A closed stdout or stderr (``>&-``) discards what the command prints, instead of failing
    it; a stream whose encoding cannot hold the tables' ± or – (``PYTHONIOENCODING=ascii``, an
    uncoerced C locale) gets them in ASCII."""
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is None:
            setattr(sys, name, open(os.devnull, "w", encoding="utf-8"))
            continue
        try:
            "±–−×…".encode(getattr(stream, "encoding", None) or "ascii")
        except (UnicodeEncodeError, LookupError):
            with contextlib.suppress(AttributeError, ValueError, OSError):
                stream.reconfigure(errors="uavho-plain")


def _raised_in(exc: BaseException, package: str, innermost: bool = True) -> bool:
    """Whether ``exc`` was raised inside ``package`` (in its innermost frame, or in any)."""
    tb, names = exc.__traceback__, []
    while tb is not None:
        names.append(str(tb.tb_frame.f_globals.get("__name__", "")))
        tb = tb.tb_next
    return any(n == package or n.startswith(package + ".")
               for n in (names[-1:] if innermost else names))


def main(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv`` and return the exit code (never raises for user mistakes)."""
    _usable_streams()
    try:
        os.getcwd()
    except FileNotFoundError:
        sys.stderr.write("uavho: error: the current folder no longer exists (it was removed "
                         "after this shell entered it); cd into a folder that exists\n")
        return 1
    command = typer.main.get_command(app)
    argv = sys.argv[1:] if argv is None else argv
    common = sys.modules.get("uavho.cli._common")
    if common is not None:  # (an earlier in-process call's)
        common.explained = False
    code = _main(command, argv)
    common = sys.modules.get("uavho.cli._common")
    if code in (129, 130, 143) and not (common is not None and common.explained):
        # an interrupt no command explained (Typer turns one it sees into a silent 130)
        sys.stderr.write("uavho: interrupted\n")
    return code


def _main(command, argv: list[str]) -> int:
    try:  # (reading the options imports the command's module: a Ctrl-C may come meanwhile)
        odd = odd_number(option_values(command, argv))
        if odd is not None:
            sys.stderr.write(f"uavho: error: {odd[0]} {odd[1]!r} is not a number as uavho reads "
                             "them: write numbers in ASCII digits, e.g. 40, -65.5 or 1e-7\n")
            return 2
        twice = repeated_option(command, argv)
        if twice is not None:
            sys.stderr.write(f"uavho: error: {twice} (see uavho {argv[0]} --help)\n")
            return 2
        empty = empty_path(command, argv)
        if empty is not None:
            sys.stderr.write(f"uavho: error: {empty} is an empty path: give a file or folder "
                             f"name (see uavho {argv[0]} --help)\n")
            return 2
        rv = command.main(args=argv or ["--help"], prog_name="uavho", standalone_mode=False)
    except UavhoError as exc:
        sys.stderr.write(f"uavho: error: {user_message(exc, argv)}\n")
        return 1
    except typer.TyperException as exc:  # usage errors: bad option, missing value, ...
        sys.stderr.write(f"uavho: error: {usage_message(exc, argv)}\n")
        return exc.exit_code or 2
    except (typer.Abort, KeyboardInterrupt) as exc:  # (inside a command, Typer exits 130)
        return _interrupted_code(exc)  # (main says it)
    except SystemError as exc:  # Ctrl-C that landed inside a jitted call
        if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            return _interrupted_code(exc)
        raise
    except typer.Exit as exc:
        return exc.exit_code
    except OSError as exc:  # the machine, not uavho: a full or read-only disk, a quota, ...
        if exc.errno not in SYSTEM_ERRNOS:
            raise
        where = f" {exc.filename!r}" if exc.filename else ""
        if not where and (getattr(exc, "uavho_where", None)
                          or _raised_in(exc, "rich", innermost=False)):
            where = " standard output"  # (> /dev/full: stderr's failure could not be said)
        sys.stderr.write(f"uavho: error: cannot write or read{where}: "
                         f"{exc.strerror or exc}; what was already written is kept\n")
        return 1
    except ValueError as exc:  # a NUMBA_* setting Numba refuses when it first runs threads
        if not _raised_in(exc, "numba.np.ufunc.parallel"):
            raise
        why = " ".join(str(exc).split())  # (its threading layers' text runs over lines)
        sys.stderr.write(f"uavho: error: Numba cannot run with this environment ({why}); fix "
                         "or unset the NUMBA_* variable (NUMBA_THREADING_LAYER: default, "
                         "workqueue, omp or tbb, the last two only where installed)\n")
        return 1
    return rv if isinstance(rv, int) else 0


def _interrupted_code(exc: BaseException) -> int:
    """143 (128 + SIGTERM) when a SIGTERM (:class:`uavho.errors.Terminated`) is ``exc`` or what
    it came from, else Ctrl-C's 130."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, Terminated):
            return 128 + exc.signum
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return 130


def run() -> None:
    """Console-script entry point."""
    code = main()
    # the command is done and its files are written: a Ctrl-C now would only interrupt the
    # interpreter's exit (a traceback from whatever finaliser it lands in, and exit code 0), a
    # SIGTERM turn its exit code into death by the signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    for sig in HANGUP:
        signal.signal(sig, signal.SIG_IGN)
    sys.exit(code)
