"""CLI commands of netem mode: `dualtele netns clean` and `dualtele netns plan`."""

from __future__ import annotations

from pathlib import Path

import click

from dualtele.cli import UserError, config_argument, load, user_errors


@click.group()
def netns() -> None:
    """Network namespaces and tc netem qdiscs of netem mode (docs/network.md)."""


@netns.command("clean")
@click.option("--all", "everything", is_flag=True, help="also the namespaces of runs still going")
@user_errors
def clean_cmd(everything: bool) -> None:
    """Remove the namespaces (and their links and qdiscs) of runs whose launcher is gone."""
    import os

    from dualtele.transport.netem import clean
    if os.geteuid() != 0:
        raise UserError("netns clean: needs root (ip netns)")
    gone = clean(everything)
    click.echo(f"removed {len(gone)} namespaces" + (f": {', '.join(gone)}" if gone else ""))


@netns.command("plan")
@config_argument
@click.option("--machines", default=None, metavar="m1=IP,m2=IP,slave=IP",
              help="print the qdiscs for three real machines (one NIC each) instead of the namespaces")
@click.option("--dev", default="eth0", show_default=True, help="--machines: the NIC on every machine")
@user_errors
def plan_cmd(config: Path, overrides, machines: str | None, dev: str) -> None:
    """Print the ip/tc commands netem mode runs for CONFIG (or would run on three machines)."""
    from dualtele.transport.netem import NetemError, plan
    cfg = load(config, overrides)
    try:
        click.echo(plan(cfg, machines, dev))
    except NetemError as e:
        raise UserError(str(e)) from None


def register(cli: click.Group) -> None:
    cli.add_command(netns)
