"""CLI commands of the three-process runtime: `node`, `launch`, `report`."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import click

from dualtele.cli import UserError, config_argument, load, user_errors
from dualtele.config import ConfigError
from dualtele.early import pending, release_signals
from dualtele.io.rundir import OutputError, check_writable, refuse_foreign


def process_options(fn):
    """--rerun and --rt-priority, shared by `node` and `launch` (which passes them on)."""
    fn = click.option("--rt-priority", type=click.IntRange(0, 99), default=0, show_default=True,
                      help="run the loop thread SCHED_FIFO at this priority (needs root or CAP_SYS_NICE); "
                           "0: normal")(fn)
    return click.option("--rerun", "rerun_mode", type=click.Choice(["off", "save", "connect", "spawn"]),
                        default=None, help="Rerun logging, instead of rerun.mode (default off): "
                                           "save writes <out>/<node>.rrd")(fn)


REPORT_RESERVE_BYTES = 256 * 1024   # disk space `launch` holds back for the report (metrics ~15 KB, figures ~150 KB)


@click.command()
@click.argument("name", type=click.Choice(["master1", "master2", "slave"]))
@config_argument
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="run folder (shared by the three nodes on one machine): <node>.csv, <node>.stats.json")
@click.option("--overwrite", is_flag=True, help="replace this node's outputs already in --out")
@process_options
@user_errors
def node(name: str, config: Path, overrides: tuple[str, ...], out: Path, overwrite: bool,
         rerun_mode: str | None, rt_priority: int) -> None:
    """Run one node (master1, master2 or slave) of CONFIG as a real-time process over Zenoh.

    Start the three in any order; each waits for the other two (transport.start_timeout)
    and they start together. Its log goes to stderr and to <out>/<node>.log. Exit: 0
    finished, 2 config/output/key-file error or its port in use, 3 a peer never appeared,
    4 stopped at a peer's request,
    5 a peer runs another experiment, 6 lost a peer, 7 a file could not be written (disk
    full: the CSV keeps every complete row), 8 the launcher died, 128+N stopped by signal N
    (outputs written; every stop ramps the device out over safety.stop_ramp)."""
    from dualtele.runtime.logsink import LogSink
    from dualtele.runtime.realtime import CLI_NAMES, NodeProcess
    from dualtele.transport.preflight import node_preflight
    from dualtele.viz.rerun_log import node_logger

    cfg = load(config, overrides)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    refuse_foreign(out, overwrite)
    check_writable(out)
    creds = node_preflight(cfg, CLI_NAMES[name])    # credentials and port, before anything is written
    proc = NodeProcess(cfg, CLI_NAMES[name], out, overwrite, rt_priority=rt_priority,
                       creds=creds)  # checks/clears this node's outputs
    # from here on every line (ours, click's, warnings, a traceback) goes to stderr and to
    # <node>.log, and a lost pipe or a full disk never stops the node (runtime/logsink.py)
    sink = LogSink(sys.__stderr__, out / f"{proc.node}.log")
    sys.stderr = sys.stdout = sink
    proc.log = sink
    code = 1
    try:
        if overwrite:
            for f in (f"{proc.node}.rrd", f"{proc.node}.rerun.json"):
                (out / f).unlink(missing_ok=True)
        logger = node_logger(cfg, proc.node, out, rerun_mode)      # None for off
        if logger is not None:
            proc.observers.append(logger)
        try:
            outcome = proc.run()
        finally:
            if logger is not None:
                logger.close()
        code = outcome.exit_code
        sink(outcome.message)
        for p in sink.problems():
            sink(f"{proc.node}: log: {p}")
    except (OutputError, ConfigError) as e:     # e.g. the folder became unwritable, a port taken since: exit 2
        sink(f"Error: {e}")
        code = 2
    except Exception:            # noqa: BLE001 - a bug: its traceback goes to the log too
        import traceback
        traceback.print_exc()
        code = 1
    finally:
        sink.close(timeout=1.0)
        # Every output is closed and complete here (CSV, stats, .rrd flushed, Zenoh session
        # closed); skip the interpreter's teardown, which took 0.5-1.5 s (rerun, zenoh, pinocchio
        # finalisers) and would break the "all nodes stop within 1 s" promise of docs/faults.md.
        os._exit(code)


@click.command()
@config_argument
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="run folder to write (the three nodes' outputs, metrics.json, figures)")
@click.option("--overwrite", is_flag=True, help="replace a run already in --out")
@process_options
@user_errors
def launch(config: Path, overrides: tuple[str, ...], out: Path, overwrite: bool, rerun_mode: str | None,
           rt_priority: int) -> None:
    """Start the three nodes of CONFIG as processes, stream their logs, wait, and report.

    Ctrl-C stops all three (they still write their outputs). With --overwrite the earlier run
    is set aside and removed only once the three nodes have started; if they do not, it is
    put back as it was."""
    from dualtele.io.rundir import SpaceReserve, prepare_run_dir
    from dualtele.runtime.launcher import START_ORDER, Launcher
    from dualtele.viz.rerun_log import RUN_ID_ENV, new_run_id

    cfg = load(config, overrides)                       # fail early, once, on a bad config
    _before_launch(cfg, out, overwrite, rerun_mode)
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    interrupted.extend(pending())      # a Ctrl-C while the CLI was importing
    if interrupted:
        click.echo(f"launch: {signal.Signals(interrupted[0]).name} before the start; nothing was run", err=True)
        sys.exit(128 + interrupted[0])
    out, previous = prepare_run_dir(out, overwrite)     # an earlier run is set aside, not deleted
    limit = cfg.transport.start_timeout + cfg.timing.duration * 3 + 60.0
    reserve = SpaceReserve(out / ".launch.reserve", REPORT_RESERVE_BYTES)   # anonymous: gone with us
    netns, shared, per_node = None, [], {}

    def started() -> bool:             # each node makes its CSV at the agreed start (runtime/nodefiles.py)
        return all((out / f"{n}.csv").exists() for n in START_ORDER)

    def should_stop() -> bool:
        nonlocal previous
        if previous is not None and started():
            previous.discard()         # the new run is under way: the earlier one goes
            previous = None
        return bool(interrupted)
    codes, made = {}, []
    try:
        if cfg.transport.impairment == "netem":      # namespaces and qdiscs (transport/netem.py)
            from dualtele.transport.netem import NetemError, for_launch
            try:
                netns, shared, per_node = for_launch(cfg, lambda s: click.echo(s, err=True))
            except NetemError as e:
                raise UserError(f"launch: {e}") from None
        extra = ((["--rerun", rerun_mode] if rerun_mode else []) + (["--rt-priority", str(rt_priority)] if rt_priority else [])
                 + (["--overwrite"] if overwrite else []))     # the nodes then accept other files in --out
        with Launcher(config, out, list(overrides) + shared, extra_args=extra, wrap=netns.wrap() if netns else None,
                      env={RUN_ID_ENV: new_run_id()}) as la:      # one Rerun recording id for the three
            for n in START_ORDER:
                la.start(n, per_node.get(n, ()))
            codes = la.wait(timeout=limit, should_stop=should_stop)
            if interrupted:
                click.echo("launch: stopping the three nodes", err=True)
                codes = la.stop(grace_s=15.0)
            elif la.running():
                click.echo(f"launch: nodes still running after {limit:.0f} s; stopping them", err=True)
                codes = la.stop(grace_s=10.0)
    finally:
        if netns is not None:
            netns.remove()
        release_signals()      # Python's defaults for the report
        reserve.release()      # room for the report, should the nodes have filled the disk
        should_stop()          # every node is gone: a run that started discards the earlier one
        made = [n for n in START_ORDER if (out / f"{n}.csv").exists()] if previous is None else []
        if previous is not None:
            previous.restore()
            click.echo(f"launch: the run did not start; {out} holds the earlier run again, as it was", err=True)
    _after_launch(out, codes, made)
    if interrupted:
        sys.exit(128 + interrupted[0])
    if any(c != 0 for c in codes.values()):
        sys.exit(1)


def _before_launch(cfg, out: Path, overwrite: bool, rerun_mode: str | None) -> None:
    """What `launch` checks and prepares before any node starts."""
    from dualtele.io.rundir import check_run_dir, recover
    from dualtele.transport.preflight import check_ports, launch_preflight
    from dualtele.viz.rerun_log import spawn_viewer
    launch_preflight(cfg)                               # the credentials it names, before anything
    if note := recover(out):
        click.echo(f"launch: {note}", err=True)
    check_run_dir(out, overwrite)                       # refused here, before anything starts
    check_ports(cfg)                                    # the three listen ports are free
    if (rerun_mode or cfg.rerun.mode) == "spawn":
        spawn_viewer(cfg)                               # one viewer; the nodes stream to it


def _after_launch(out: Path, codes: dict, made: list) -> None:
    """Each node's exit, then the report of a run that started."""
    from dualtele.runtime.launcher import CLI_OF, describe_exit
    from dualtele.runtime.report import report, summary
    for n, c in codes.items():
        click.echo(f"launch: {CLI_OF[n]:>7}: {describe_exit(c)}", err=True)
    if not made:
        click.echo("launch: no report: the nodes never started the run", err=True)
        return
    try:
        metrics = report(out)
    except OutputError as e:      # unusable outputs: say so, keep the nodes' exit codes
        click.echo(f"launch: no report: {e}", err=True)
        return
    click.echo(f"{out}: {summary(metrics)}")


@click.command("report")
@click.argument("run_dir", type=click.Path(file_okay=False, path_type=Path))
@user_errors
def report_cmd(run_dir: Path) -> None:
    """Merge the three nodes' outputs in RUN_DIR into metrics.json and figures.

    A run whose nodes did not all finish (a node killed, a lock-step run interrupted) gets
    metrics over what was recorded, marked `runner.complete: false` with the missing files."""
    from dualtele.io.rundir import recover
    from dualtele.runtime.report import report, summary
    if note := recover(run_dir):
        click.echo(f"report: {note}", err=True)
    metrics = report(run_dir)
    click.echo(f"{run_dir}: {summary(metrics)}")


def register(cli: click.Group) -> None:
    cli.add_command(node)
    cli.add_command(launch)
    cli.add_command(report_cmd)
