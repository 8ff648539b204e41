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


config_app = typer.Typer(help="Configuration files (TOML).", no_args_is_help=True)
app.add_typer(config_app, name="config")


@config_app.command("dump")
def config_dump(
    out: str = typer.Option(None, "--out", "-o", help="Write to this file instead of standard output."),
    config: str = typer.Option(None, "--config", help="Start from this TOML file instead of the defaults."),
    force: bool = typer.Option(False, "--force", help="Overwrite --out if it exists."),
) -> None:
    """Print (or write) the configuration as TOML: the defaults, or --config after validation."""
    from .config import Config

    cfg = Config.from_toml(config) if config else Config()
    if out:
        cfg.write_toml(out, overwrite=force)
    else:
        typer.echo(cfg.to_toml(), nl=False)
