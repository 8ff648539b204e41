"""excavision command line (typer + rich). Heavy imports happen inside the commands."""
from __future__ import annotations

import typer

app = typer.Typer(help="excavision: which metal object, where, and how sure.", no_args_is_help=True,
                  add_completion=False)


def _version(value: bool) -> None:
    if value:
        from . import _core  # proves the native module imports

        typer.echo(f"excavision {_core.__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version (importing the native module) and exit."),
) -> None:
    """excavision command line."""
