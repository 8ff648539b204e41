"""excavision command line (typer + rich). Heavy imports happen inside the commands."""
from __future__ import annotations

import typer

app = typer.Typer(help="excavision: which metal object, where, and how sure.", no_args_is_help=True,
                  add_completion=False, pretty_exceptions_enable=False)


def run() -> None:
    """Console entry point: bad input ends with one clear line on stderr and exit code 1."""
    from .errors import FileFormatError, InvalidInputError

    try:
        app()
    except (InvalidInputError, FileFormatError, FileExistsError, FileNotFoundError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise SystemExit(1) from None
    except KeyError as exc:
        typer.echo(f"error: {exc.args[0] if exc.args else exc}", err=True)
        raise SystemExit(1) from None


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


mf_app = typer.Typer(help="Metal finder: plan the scan, fuse the readings.", no_args_is_help=True)
app.add_typer(mf_app, name="metalfinder")


def _detector(path: str | None):
    from .metalfinder import Detector

    if not path:
        return Detector()
    import tomllib
    from dataclasses import fields

    from .errors import FileFormatError

    from pathlib import Path

    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise FileFormatError(f"{path}: cannot read detector TOML ({exc})") from None
    known = {f.name for f in fields(Detector)}
    unknown = set(data) - known
    if unknown:
        raise FileFormatError(f"{path}: unknown detector field(s) {sorted(unknown)}; known: {sorted(known)}")
    from .errors import InvalidInputError

    try:
        return Detector(**data)
    except InvalidInputError as exc:
        raise FileFormatError(f"{path}: {exc}") from None


def _write_json(path: str, data: dict, force: bool) -> None:
    from pathlib import Path

    from .io import write_json

    write_json(Path(path), data, overwrite=force)


def _hypotheses(report: str, detection: str, catalog: str | None):
    from .catalog import Catalog
    from .io import find_detection, read_report
    from .metalfinder import hypotheses_from_detection

    det = find_detection(read_report(report), detection)
    cat = Catalog.from_toml(catalog) if catalog else Catalog.builtin()
    return hypotheses_from_detection(det, cat)


@mf_app.command("plan")
def metalfinder_plan(
    report: str = typer.Argument(..., help="JSON report of `excavision identify`."),
    detection: str = typer.Option(..., "--detection", help="Detection id, \"<scene_id>/<im_id>/<n>\"."),
    out: str = typer.Option(..., "--out", help="Plan JSON to write."),
    lines: int = typer.Option(2, "--lines", min=1, help="How many scan lines to plan."),
    detector: str = typer.Option(None, "--detector", help="Detector TOML (coil_radius_mm, height_mm, gain, ...)."),
    catalog: str = typer.Option(None, "--catalog", help="Catalog TOML (default: built-in)."),
    force: bool = typer.Option(False, "--force", help="Overwrite --out."),
) -> None:
    """Scan lines that best separate the detection's candidates, band width and keep-out zones."""
    from .metalfinder import plan

    p = plan(_hypotheses(report, detection, catalog), _detector(detector), n_lines=lines)
    p["detection"] = detection
    _write_json(out, p, force)
    typer.echo(f"{len(p['lines'])} lines, band width {p['band_width_mm']:.0f} mm, "
               f"{len(p['keep_out'])} keep-out zone(s) -> {out}")


@mf_app.command("fuse")
def metalfinder_fuse(
    report: str = typer.Argument(..., help="JSON report of `excavision identify`."),
    readings: str = typer.Argument(..., help="Readings CSV: x_mm,y_mm,z_mm,value[,line]."),
    detection: str = typer.Option(..., "--detection", help="Detection id, \"<scene_id>/<im_id>/<n>\"."),
    out: str = typer.Option(None, "--out", help="Fused JSON to write (default: print)."),
    lines_left: int = typer.Option(1, "--lines-left", min=0, help="Scan lines the plan still allows."),
    detector: str = typer.Option(None, "--detector", help="Detector TOML."),
    catalog: str = typer.Option(None, "--catalog", help="Catalog TOML (default: built-in)."),
    force: bool = typer.Option(False, "--force", help="Overwrite --out."),
) -> None:
    """Posterior over the candidates and `other`, refined pose, flags and a decision."""
    import json

    from .metalfinder import fuse, read_readings_csv

    det = _detector(detector)
    result = fuse(_hypotheses(report, detection, catalog), read_readings_csv(readings, det.sample_spacing_mm), det,
                  lines_left=lines_left).to_json()
    result["detection"] = detection
    if out:
        _write_json(out, result, force)
        typer.echo(f"{result['decision']}: best {result['best']} (p = {result['posterior'][result['best']]:.3f}) -> {out}")
    else:
        typer.echo(json.dumps(result, indent=1))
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


def _progress(label: str):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), transient=True)


def _parse_roi(text: str | None):
    """--roi: None, 'x,y,width,height', or a JSON file with [x, y, w, h] or [[x, y], ...]."""
    import json
    from pathlib import Path

    from .errors import FileFormatError, InvalidInputError

    if text is None:
        return None
    if Path(text).is_file():
        try:
            return json.loads(Path(text).read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise FileFormatError(f"{text}: not a JSON ROI ({e})") from None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise InvalidInputError(f"--roi {text!r}: expected 'x,y,width,height' or an existing JSON file") from None
    if len(vals) != 4:
        raise InvalidInputError(f"--roi {text!r}: expected 4 numbers x,y,width,height, got {len(vals)}")
    return vals


@app.command()
def identify(
    dataset: str = typer.Argument(..., help="BOP dataset directory."),
    split: str = typer.Option("test", "--split", help="Dataset split."),
    source: str = typer.Option("depth", "--source", help="depth (depth/*.png) or stereo (stereo/*.png, trinocular)."),
    out: str = typer.Option(None, "--out", help="BOP results CSV to write."),
    report: str = typer.Option(None, "--report", help="JSON report to write (CONTRACT §5)."),
    config: str = typer.Option(None, "--config", help="Configuration TOML (default: built-in defaults)."),
    jobs: int = typer.Option(1, "--jobs", min=1, help="Worker processes."),
    force: bool = typer.Option(False, "--force", help="Overwrite --out / --report."),
    roi: str = typer.Option(None, "--roi", help="Part of every image to use, e.g. to exclude the container: "
                            "'x,y,width,height' in pixels, or a JSON file holding [x, y, width, height] or a "
                            "polygon [[x, y], ...]. Default: the whole image."),
) -> None:
    """Identify every image: type, pose, covariance, observability, candidates."""
    from pathlib import Path

    from . import io
    from .config import Config
    from .pipeline import identify_dataset

    for p in (out, report):
        if p and Path(p).exists() and not force:
            raise FileExistsError(f"{p}: exists; pass --force to replace it")
    cfg = Config.from_toml(config) if config else Config()
    with _progress("identify") as bar:
        task = bar.add_task("images", total=None)
        rows, rep = identify_dataset(dataset, split, source, cfg, jobs,
                                     progress=lambda done, total: bar.update(task, completed=done, total=total),
                                     roi=_parse_roi(roi))
    if out:
        io.write_results_csv(out, rows, overwrite=force)
    if report:
        io.write_report(report, rep, overwrite=force)
    n_det = sum(len(i["detections"]) for i in rep["images"])
    typer.echo(f"{len(rep['images'])} images, {n_det} detections" + (f" -> {out}" if out else "")
               + (f", {report}" if report else ""))


@app.command("eval")
def evaluate_cmd(
    dataset: str = typer.Argument(..., help="BOP dataset with scene_gt.json."),
    results: str = typer.Argument(..., help="BOP results CSV of `excavision identify`."),
    split: str = typer.Option("test", "--split", help="Dataset split."),
    out: str = typer.Option(None, "--out", help="Also write the table as JSON."),
    force: bool = typer.Option(False, "--force", help="Overwrite --out."),
) -> None:
    """Per-condition errors (paper Table 1: x, y, z of the centre, heading, inclination) and MSSD."""
    from rich.console import Console
    from rich.table import Table

    from .pipeline import evaluate

    table_data = evaluate(dataset, results, split)
    t = Table(title="excavision eval (RMS; max in brackets; mm and degrees)")
    for col in ("condition", "objects", "found", "type ok", "x", "y", "z", "phi", "theta", "MSSD", "false"):
        t.add_column(col)
    def num(v, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    for cond, r in table_data.items():
        t.add_row(cond, str(r["objects"]), str(r["found"]), num(r["type_accuracy"], ".2f"),
                  *[f"{num(r['rms_' + k], '.1f')} ({num(r['max_' + k], '.1f')})"
                    for k in ("dx", "dy", "dz", "dphi", "dtheta")],
                  num(r["mssd_mean_mm"], ".1f"), str(r["false_detections"]))
    Console(width=max(140, Console().width)).print(t)
    if out:
        _write_json(out, table_data, force)


@app.command()
def demo(
    out: str = typer.Option("excavision-demo", "--out", help="Directory for demo.json and the figures."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulated pit."),
    force: bool = typer.Option(False, "--force", help="Replace the files of a previous demo in --out."),
) -> None:
    """Simulate a pit, identify, plan and fuse a simulated metal-finder scan, draw it all."""
    from .demo import run_demo

    run_demo(out, seed, force, log=typer.echo)


@app.command()
def show(
    dataset: str = typer.Argument(..., help="BOP dataset directory."),
    scene: int = typer.Option(..., "--scene", help="Scene id."),
    image: int = typer.Option(..., "--image", help="Image id."),
    out: str = typer.Option(..., "--out", help="Directory for the figures."),
    split: str = typer.Option("test", "--split", help="Dataset split."),
    source: str = typer.Option("depth", "--source", help="depth or stereo (trinocular range first)."),
    config: str = typer.Option(None, "--config", help="Configuration TOML (default: built-in defaults)."),
    force: bool = typer.Option(False, "--force", help="Replace figures already in --out."),
    roi: str = typer.Option(None, "--roi", help="As identify's --roi."),
) -> None:
    """Figures of every stage of one image: range, seeds, segments, axes and profiles, fitted models."""
    from .config import Config
    from .figures import show_image

    cfg = Config.from_toml(config) if config else Config()
    for p in show_image(dataset, scene, image, out, split, source, cfg, force, roi=_parse_roi(roi)):
        typer.echo(str(p))
