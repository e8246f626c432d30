"""The ``uavho`` command line: a thin Typer app.

Commands only parse, call the library and render. A :class:`uavho.errors.UavhoError` or a usage
mistake becomes one line on stderr and a non-zero exit; anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

import sys

import typer

from uavho.errors import UavhoError

app = typer.Typer(
    name="uavho",
    help="Cargo-UAV trajectory planning and cell association over LTE: radio maps, Q-learning, "
         "baselines and the exact optimum.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


@app.callback(invoke_without_command=True)
def _root(version: bool = typer.Option(False, "--version", help="Print the version and exit.",
                                       is_eager=True)) -> None:
    if version:
        from uavho import __version__
        typer.echo(__version__)
        raise typer.Exit(0)


def _register() -> None:
    """Attach the command modules (one module per command group)."""
    from uavho.cli import heatmap, plan
    app.command("build-heatmap")(heatmap.build_heatmap)
    from uavho.cli import sweep
    app.command("sweep")(sweep.sweep)
    app.command("plan")(plan.plan)
    from uavho.cli import train
    app.command("train")(train.train)
    app.command("rollout")(train.rollout)
    from uavho.cli import interop
    app.command("import-heatmap")(interop.import_heatmap)
    from uavho.cli import report
    app.command("report")(report.report)
    from uavho.cli import network
    app.command("layout")(network.layout)
    app.command("calibrate")(network.calibrate)


_register()


def main(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv`` and return the exit code (never raises for user mistakes)."""
    command = typer.main.get_command(app)
    if argv is None:
        argv = sys.argv[1:]
    if not argv:
        argv = ["--help"]
    try:
        rv = command.main(args=argv, prog_name="uavho", standalone_mode=False)
    except UavhoError as exc:
        sys.stderr.write(f"uavho: error: {exc}\n")
        return 1
    except typer.TyperException as exc:  # usage errors: bad option, missing value, ...
        msg = " ".join(exc.format_message().split())
        sys.stderr.write(f"uavho: error: {msg} (see uavho --help)\n")
        return exc.exit_code or 2
    except (typer.Abort, KeyboardInterrupt):
        sys.stderr.write("uavho: interrupted\n")
        return 130
    except SystemError as exc:  # Ctrl-C that landed inside a jitted call
        if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            sys.stderr.write("uavho: interrupted\n")
            return 130
        raise
    except typer.Exit as exc:
        return exc.exit_code
    return rv if isinstance(rv, int) else 0


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())
