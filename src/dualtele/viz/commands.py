"""`dualtele view DIR`: open a saved run's Rerun recordings (one .rrd per node) in the viewer."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import click


def run_recordings(run_dir: Path) -> list[Path]:
    """The run's .rrd files: the nodes' first (m1, m2, slave), then any others, sorted."""
    from dualtele.viz.rerun_log import NODES
    if not run_dir.is_dir():
        from dualtele.config import ConfigError
        raise ConfigError(f"{run_dir}: no such run folder")
    nodes = [run_dir / f"{n}.rrd" for n in NODES if (run_dir / f"{n}.rrd").exists()]
    rest = sorted(p for p in run_dir.glob("*.rrd") if p not in nodes)
    return nodes + rest


def viewer_command(files: list[Path], web: bool = False, port: int | None = None) -> list[str]:
    cmd = [sys.executable, "-m", "rerun"]
    if web:
        cmd.append("--web-viewer")
        if port is not None:
            cmd += ["--web-viewer-port", str(port)]
    elif port is not None:
        cmd += ["--port", str(port)]
    return cmd + [str(f) for f in files]


def register(cli: click.Group) -> None:
    from dualtele.cli import UserError, user_errors

    @cli.command()
    @click.argument("run_dir", metavar="DIR", type=click.Path(file_okay=False, path_type=Path))
    @click.option("--web", is_flag=True,
                  help="serve the web viewer instead of opening a window (works on a headless machine)")
    @click.option("--port", type=int, default=None, help="viewer port (web: the HTTP port)")
    @click.option("--print-command", is_flag=True, help="print the viewer command instead of running it")
    @user_errors
    def view(run_dir: Path, web: bool, port: int | None, print_command: bool) -> None:
        """Open the Rerun recordings of the run in DIR (saved with --rerun save) in the viewer.

        The nodes' files share one recording id, so the viewer shows them as one recording."""
        from dualtele.viz.rerun_log import has_display
        files = run_recordings(run_dir)
        if not files:
            raise UserError(f"{run_dir}: no Rerun recordings (*.rrd); run with --rerun save to write them")
        cmd = viewer_command(files, web, port)
        if print_command:
            click.echo(" ".join(cmd))
            return
        if not web and not has_display():
            raise UserError("no display to open the viewer on (DISPLAY/WAYLAND_DISPLAY unset); "
                            "use `dualtele view DIR --web` to serve it to a browser")
        raise SystemExit(subprocess.call(cmd))
