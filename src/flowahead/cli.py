"""The ``flowahead`` command. It only parses arguments and calls into the library.

Each verb lives in ``flowahead.commands.<module>`` and registers itself through a
``register(app)`` function. Command modules import only typer at the top and the library
inside the command functions, so ``flowahead --help`` starts in a fraction of a second
(see tests/cli/test_startup.py).

Errors: a :class:`~flowahead.errors.FlowaheadError` (bad input, named by its message) is
printed as one line, ``error: ...``, with exit status 2; so is a command line the parser
refuses (an unknown option, a value of the wrong type, a missing option), with the help
command to read. Any other exception is a bug in
flowahead: its traceback is printed, then a line asking to report it, exit status 1.
An interrupt (Ctrl-C) exits with status 130.
"""

from __future__ import annotations

import sys
import traceback
from importlib import import_module

import typer

from flowahead import __version__
from flowahead.errors import FlowaheadError

app = typer.Typer(
    name="flowahead",
    help=(
        "Learn online how optical flow changes with the robot's action, and anticipate collisions."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain click-style help: rich's help rendering costs ~70 ms of start-up.
    rich_markup_mode=None,
)

# Modules under flowahead.commands that define verbs; each has register(app).
COMMAND_MODULES: list[str] = [
    "flow",
    "bench",
    "import_bag",
    "simulate",
    "demo",
    "anticipation",
    "sweep",
    "live",
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"flowahead {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """flowahead: sensory anticipation of optical flow for mobile robots."""


for _name in COMMAND_MODULES:
    import_module(f"flowahead.commands.{_name}").register(app)


def _click_class(name: str) -> type[Exception]:
    """click's exception class ``name`` among typer.BadParameter's bases: typer has its
    own copy of click since 0.2x (before, click itself), and BadParameter is public in
    both."""
    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == name)


#: What the parser raises for a command line it refuses (UsageError derives from it).
ClickException = _click_class("ClickException")

BUG_MESSAGE = (
    "This is a bug in flowahead {version}; please report it with the traceback above "
    "and the command line you ran."
)


def error_line(exc: BaseException) -> str:
    """The one line a user error is reported as: ``error: <first line of its message>``."""
    text = str(exc).strip()
    return f"error: {text.splitlines()[0] if text else type(exc).__name__}"


def _usage_error_line(exc: Exception) -> str:
    """The one line a refused command line is reported as, with the help to read."""
    ctx = getattr(exc, "ctx", None)
    hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
    return f"{error_line(Exception(exc.format_message())).rstrip('.')}{hint}"


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI; return its exit status (0, 1 bug, 2 bad input, 130)."""
    try:
        # Not standalone: click's own reports of a refused command line (usage, a hint and
        # the message over four lines) come here, to be one line like every other.
        code = app(args=argv, prog_name="flowahead", standalone_mode=False)
    except ClickException as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # `flowahead` alone: its help
            exc.show()
            return 2
        print(_usage_error_line(exc), file=sys.stderr)
        return 2
    except typer.Abort:
        print("error: interrupted", file=sys.stderr)
        return 130
    except SystemExit as exc:  # a command that exits through SystemExit
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except FlowaheadError as exc:
        print(error_line(exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception:
        traceback.print_exc()
        print(BUG_MESSAGE.format(version=__version__), file=sys.stderr)
        return 1
    return code if isinstance(code, int) else 0  # click.exceptions.Exit returns its code


if __name__ == "__main__":
    sys.exit(main())
