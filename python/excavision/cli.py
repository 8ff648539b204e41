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


@app.command()
def simulate(
    out: str = typer.Argument(..., help="Output BOP dataset directory."),
    preset: str = typer.Option("paper", "--preset", help="paper (the nine conditions of Section 6) or random."),
    count: int = typer.Option(1, "--count", min=1,
                              help="paper: images (seeds) per condition and type; random: number of images."),
    seed: int = typer.Option(0, "--seed", help="Seed; the dataset is the same for the same seed."),
    stereo: bool = typer.Option(True, "--stereo/--no-stereo", help="Also render the trinocular grey images."),
    depth_noise: bool = typer.Option(True, "--depth-noise/--exact-depth",
                                     help="Stereo-like range noise at 1 mm gradation, or the exact depth."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing dataset."),
) -> None:
    """Simulate scenes with ground truth and write them as a BOP dataset."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from .errors import InvalidInputError
    from .sim.dataset import n_images, write_simulated_dataset

    if preset not in ("paper", "random"):
        raise typer.BadParameter(f"preset must be paper or random, got {preset!r}", param_hint="--preset")
    total = n_images(preset, count)
    try:
        with Progress(TextColumn("simulate"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                      transient=True) as bar:
            task = bar.add_task("images", total=total)
            n = write_simulated_dataset(out, preset, count, seed, stereo, depth_noise, force,
                                        progress=lambda done, _total: bar.update(task, completed=done))
    except (FileExistsError, InvalidInputError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"wrote {n} images ({preset}, seed {seed}) to {out}")
