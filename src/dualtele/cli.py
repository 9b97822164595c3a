"""The `dualtele` command line. Thin: parse, load the config once, call the subsystem's run().

User errors (bad files, bad values, unwritable folders) end with a one-paragraph message and
exit status 2, never a traceback. Subsystems add their commands in `_register()`.
"""

from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

if __name__ == "__main__":          # `python -m dualtele.cli`: run the one importable copy
    from dualtele.cli import main as _main
    sys.exit(_main())

import click

from dualtele.config import DIRECTIONS, ConfigError, Experiment, load_config, schema_markdown
from dualtele.early import exit_before_start, release_signals
from dualtele.io.rundir import OutputError
from dualtele.runtime.exits import EXIT_PEER_LOST, EXIT_WRITE_FAILED
from dualtele.schemes import registry
from dualtele.topology import outputs_markdown
from dualtele.transport.credentials import check_credentials


class UserError(click.ClickException):
    """Exit status 2 with a clear message (click prints 'Error: ...')."""
    exit_code = 2


def user_errors(fn):
    """Turn the project's user-facing exceptions into exit status 2 and one message."""
    @functools.wraps(fn)
    def wrapper(*a, **kw):
        try:
            return fn(*a, **kw)
        except ConfigError as e:
            raise UserError(str(e)) from None
        except OutputError as e:
            raise UserError(str(e)) from None
    return wrapper


def config_argument(fn):
    """CONFIG plus repeatable --set dotted.key=value, loaded and validated once."""
    fn = click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                      help="override one config value (repeatable), validated like the file; "
                           "d1, d2, d3 stand for delays.d1 ..., d for all three")(fn)
    fn = click.argument("config", type=click.Path(dir_okay=False, path_type=Path))(fn)
    return fn


def load(config: Path, overrides: tuple[str, ...]) -> Experiment:
    return load_config(config, overrides)


SIGNAL_COMMANDS = ("node", "launch", "run")    # they install their own handlers (see dualtele/early.py)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="dualtele")
@click.pass_context
def cli(ctx: click.Context) -> None:
    """dualtele: dual-user teleoperation under unknown constant delays."""
    if ctx.invoked_subcommand not in SIGNAL_COMMANDS:
        release_signals()


@cli.command()
@config_argument
@user_errors
def validate(config: Path, overrides: tuple[str, ...]) -> None:
    """Check CONFIG (and overrides) without running it."""
    cfg = load(config, overrides)
    check_credentials(cfg)                  # the key file or certificates it names, as a node reads them
    click.echo(f"{config}: ok ({cfg.name}, {cfg.timing.n_ticks} ticks at {1 / cfg.timing.Ts:g} Hz, "
               f"alpha={cfg.alpha}, d=({cfg.delays.d1}, {cfg.delays.d2}, {cfg.delays.d3}) s, hash {cfg.hash()})")
    if (late := _unheard_channel(cfg)) is not None:
        click.echo(f"{config}: warning: {late}", err=True)


def _unheard_channel(cfg) -> str | None:
    """A direction whose base delay is not below safety.first_message_timeout: its receiver
    will count the sender as lost before anything arrives (docs/faults.md)."""
    bound = cfg.safety.first_message_timeout
    for s, r in DIRECTIONS:
        if (d := cfg.base_delay(s, r)) >= bound:
            return (f"{s}->{r} is delayed {d:g} s, not less than safety.first_message_timeout = {bound:g} s: "
                    f"{r} will count {s} as lost before its first message arrives; raise the bound "
                    f"(--set safety.first_message_timeout=...) to run it")
    return None


@cli.command()
@config_argument
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="run folder to write (time series, metrics.json, figures)")
@click.option("--overwrite", is_flag=True, help="replace a run already in --out")
@click.option("--no-progress", is_flag=True, help="no progress bar")
@click.option("--rerun", "rerun_mode", type=click.Choice(["off", "save", "connect", "spawn"]), default=None,
              help="Rerun logging, instead of rerun.mode (default off): save writes <out>/<node>.rrd")
@user_errors
def run(config: Path, overrides: tuple[str, ...], out: Path, overwrite: bool, no_progress: bool,
        rerun_mode: str | None) -> None:
    """Run CONFIG in the deterministic single-process lock-step runner.

    Exit: 0 done (also when the run diverged: that is a result), 2 config/output error,
    6 stopped by the safety guard (a lost peer), 7 a file could not be written (disk full: stopped, complete rows kept), 130 Ctrl-C."""
    from dualtele.runtime.lockstep import RunInterrupted, RunWriteFailed
    from dualtele.runtime.lockstep import run as run_lockstep
    from dualtele.viz.rerun_log import make_logger

    exit_before_start("dualtele run")     # until the kernels are compiled a Ctrl-C ends it at once: nothing is written
    try:
        cfg = load(config, overrides)
        logger = make_logger(cfg, out, rerun_mode)      # None for off
        result = run_lockstep(cfg, out_dir=out, overwrite=overwrite, progress=not no_progress,
                              observers=[logger] if logger is not None else (), ready=release_signals)
    except RunInterrupted as e:
        click.echo(f"dualtele run: {e}", err=True)
        sys.exit(130)
    except RunWriteFailed as e:
        click.echo(f"dualtele run: {e}", err=True)
        sys.exit(EXIT_WRITE_FAILED)
    finally:
        release_signals()
    m = result.metrics
    stop = m["safety"]["stop"]
    click.echo(f"{out}: {'STOPPED EARLY' if stop else 'within limits' if m['within_limits'] else 'LEFT ITS LIMITS'}; "
               f"x_s nrmse {_fmt(m['objectives']['x_s']['nrmse'])}, "
               f"F_e nrmse {_fmt(m['objectives']['F_e']['nrmse'])}"
               + (f", max|S| {m['sliding']['max_abs_S']:.3g}" if m['sliding']['max_abs_S'] is not None else "")
               + ("" if cfg.scheme == "paper" else f" ({registry.name_of(cfg.scheme)} scheme)"))
    if stop:
        click.echo(f"  stopped: {stop} (outputs written)", err=True)
        sys.exit(EXIT_PEER_LOST)
    if not m["within_limits"]:
        click.echo(f"  diverged: {m.get('diverged')}", err=True)


@cli.command()
@click.option("--markdown", is_flag=True, help="print the field reference as Markdown (docs/config.md)")
@click.option("--outputs", is_flag=True, help="print the recorded columns of each node as Markdown (docs/outputs.md)")
@click.option("--scheme", default="paper", show_default=True,
              help="with --outputs: the columns under this control scheme: a shipped or installed one's name, a "
                   "module or a .py file (docs/schemes.md, docs/extending.md)")
def schema(markdown: bool, outputs: bool, scheme: str) -> None:
    """Print the configuration schema (JSON schema, or the Markdown field reference), or the
    nodes' recorded columns (from the signal declaration)."""
    if outputs:
        try:
            ref = registry.resolve(scheme, Path.cwd())
        except registry.SchemeError as e:
            raise UserError(f"schema --scheme: {e}") from None
        click.echo(outputs_markdown(ref))
    elif markdown:
        click.echo(schema_markdown())
    else:
        click.echo(json.dumps(Experiment.model_json_schema(), indent=1))


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def _register() -> None:
    """Subsystem commands (each module defines click commands and adds them here)."""
    import importlib
    for mod in ("dualtele.analysis.commands",    # passivity, stability, sweep
                "dualtele.runtime.commands",     # node, launch, report
                "dualtele.transport.commands",   # keys, certs
                "dualtele.viz.commands",         # view
                "dualtele.devices.commands",     # devices, devices check, devices identify
                "dualtele.transport.netem_commands"):   # netns
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name is None or not mod.startswith(e.name):
                raise
            continue
        m.register(cli)


_register()


def main() -> None:
    cli(prog_name="dualtele")

