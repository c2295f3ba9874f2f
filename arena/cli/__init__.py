"""The `arena` command line: flags, one library call per command, one-line errors and display.

`application` holds the typer app and what the commands share; each command group is a module of its own.
Importing this package registers every command and loads no part of the library above the engine."""

from __future__ import annotations

from typing import Any, cast

import typer

from arena.cli import onnx, scenarios, tournaments, training  # noqa: F401  (each registers its commands on `app`)
from arena.cli.application import app, invoked_only

__all__ = ["app", "main"]


def main() -> None:
    """Console entry point: usage errors as one line on stderr (exit 2), never a traceback."""
    import sys
    import warnings

    warnings.formatwarning = lambda message, category, *rest: f"warning: {message}\n"  # one line, no excerpt
    try:
        # the code of a typer.Exit raised inside a command
        code = invoked_only(app, sys.argv[1:])(standalone_mode=False)
    except typer.Exit as done:
        code = done.exit_code
    except typer.Abort:
        typer.secho("error: aborted", err=True, fg=typer.colors.RED)
        code = 130
    except Exception as error:  # typer's (or click's) usage errors, duck-typed: typer now vendors click
        if not (hasattr(error, "format_message") and hasattr(error, "exit_code")):
            raise
        if type(error).__name__ == "NoArgsIsHelpError":
            cast(Any, error).show()
            sys.exit(0)
        typer.secho(f"error: {error.format_message()}", err=True, fg=typer.colors.RED)
        code = error.exit_code
    sys.exit(code if isinstance(code, int) else 0)

