"""CLI commands of the stability analysis: ``passivity``, ``stability``, ``sweep``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from dualtele.cli import UserError, config_argument, load, user_errors


def _json(obj) -> str:
    def fix(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None if v != v else ("inf" if v > 0 else "-inf")
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [fix(x) for x in v]
        return v
    return json.dumps(fix(obj), indent=1)


def _plot_path(config: Path, given: Path | None, suffix: str) -> Path:
    return given if given is not None else Path(f"{config.stem}-{suffix}.png")


@click.command()
@config_argument
@click.option("--w-min", type=float, default=None, help="lowest frequency [rad/s] (default 1e-3)")
@click.option("--w-max", type=float, default=None, help="highest frequency [rad/s] (default pi/Ts, the Nyquist frequency)")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG of the min eigenvalue against frequency (default ./<config>-passivity.png)")
@click.option("--no-plot", is_flag=True, help="do not write the figure")
@click.option("--json", "as_json", is_flag=True, help="print the result as JSON")
@user_errors
def passivity(config: Path, overrides, w_min, w_max, plot_path, no_plot, as_json) -> None:
    """Is the 3-port network passive? Min eigenvalue of the Hermitian part of H(jw) (eqs. 26-35)."""
    from dualtele.analysis import passivity as P
    from dualtele.analysis.hybrid import params_from_config

    cfg = load(config, overrides)
    p = params_from_config(cfg)
    w_min = P.DEFAULT_W_MIN if w_min is None else w_min
    w_max = math.pi / p.Ts if w_max is None else w_max
    if not (math.isfinite(w_min) and math.isfinite(w_max) and 0 < w_min < w_max):
        raise UserError(f"frequency band must satisfy 0 < --w-min < --w-max, got [{w_min}, {w_max}] rad/s")
    res = P.analyse(p, w_min, w_max)
    fig = None
    if not no_plot:
        fig = _plot_path(config, plot_path, "passivity")
        try:
            fig.parent.mkdir(parents=True, exist_ok=True)
            P.plot(res, fig, cfg.name)
        except OSError as e:
            raise UserError(f"{fig}: cannot write the figure: {e}") from None
    d = res.to_dict()
    d.update(config=str(config), alpha=p.alpha, delays_s=[p.d1, p.d2, p.d3], figure=str(fig) if fig else None)
    if as_json:
        click.echo(_json(d))
        return
    lo, hi = res.band
    click.echo(f"{config}: band [{lo:g}, {hi:g}] rad/s, {res.grid.describe()}")
    click.echo(f"  law (eqs. 27-35): min eigenvalue of (H + H*)/2 = {res.min_eig:.6g} at w = {res.w_at_min:.6g} rad/s; "
               f"negative on {100 * res.fraction_negative:.1f}% of the grid")
    click.echo(f"  -> {'PASSIVE within this band' if res.passive_in_band else 'NOT passive'} for these parameters")
    click.echo(f"  ideal (eq. 26): min eigenvalue {res.lam_min_ideal:.6g} at every w -> "
               f"{'passive' if res.ideal_passive else 'NOT passive'}")
    click.echo("  positive real on the whole axis: no, for any impedances and alpha:")
    for o in res.obstructions:
        click.echo(f"    - {o}")
    if fig:
        click.echo(f"  figure: {fig}")


@click.command()
@config_argument
@click.option("--simulate", is_flag=True, help="also run the lock-step simulation of CONFIG and compare")
@click.option("--collocation", type=click.IntRange(8, 400), default=None,
              help="Chebyshev collocation points of the spectral method (default: from the delays)")
@click.option("--json", "as_json", is_flag=True, help="print the result as JSON")
@user_errors
def stability(config: Path, overrides, simulate, collocation, as_json) -> None:
    """Is the closed loop (law + hands + environment) stable? Rightmost characteristic roots."""
    from dualtele.analysis import stability as S
    from dualtele.analysis.hybrid import params_from_config

    cfg = load(config, overrides)
    p = params_from_config(cfg)
    res = S.analyse(p, N=collocation)
    d = res.to_dict()
    d["config"] = str(config)
    if simulate:
        d["simulation"] = S.simulate_check(cfg)
        d["agrees"] = d["simulation"]["stable"] == res.stable
    if as_json:
        click.echo(_json(d))
        return
    verdict = "STABLE" if res.stable else "UNSTABLE"
    click.echo(f"{config}: {verdict} (continuous closed loop), margin {res.margin:.4g} 1/s "
               f"(decay rate of the slowest mode; negative = growth rate), set by the {res.dominant}")
    for z in res.rightmost[:4]:
        click.echo(f"  root {z.real:+.4f} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.4f}j 1/s  "
                   f"({abs(z.imag) / (2 * math.pi):.3g} Hz)")
    ea = res.essential_abscissa
    click.echo(f"  essential (neutral) spectrum: Re s -> {ea:.4g} 1/s [{res.essential_method}]; "
               f"robust neutral gain {res.robust_neutral_gain:.4g} (< 1: robust to small delay changes)")
    click.echo(f"  sliding-surface mode: {res.sliding_root:.4g} 1/s (-K_slid/phi)")
    for n in res.notes:
        click.echo(f"  note: {n}")
    if simulate:
        sim = d["simulation"]
        click.echo(f"  simulation ({sim['duration_s']:g} s): {'stable' if sim['stable'] else 'UNSTABLE'}"
                   + (f" ({sim['diverged']})" if sim["diverged"] else "")
                   + (f"; envelope growth {sim['growth_rate_per_s']:+.3g} 1/s" if sim["growth_rate_per_s"] is not None else "")
                   + f" -> {'agrees' if d['agrees'] else 'DISAGREES'} with the analysis")


@click.command()
@config_argument
@click.option("--vary", "varies", multiple=True, required=True, metavar="KEY=SPEC",
              help="a swept key: start:stop:step (inclusive) or a,b,c; d1/d2/d3 mean delays.d1/... (repeatable)")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="sweep folder: sweep.csv (one row per point, appended as points finish), map.png, sweep.json")
@click.option("--analytic", is_flag=True, help="also run the stability and passivity analyses at every point")
@click.option("--workers", type=click.IntRange(1, 256), default=None, help="processes (default: all cores)")
@click.option("--no-progress", is_flag=True, help="no progress bar")
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
@user_errors
def sweep(config: Path, overrides, varies, out, analytic, workers, no_progress, as_json) -> None:
    """Run the lock-step simulation over a parameter grid (resumable; parallel over cores)."""
    from dualtele.analysis.sweep import Sweep, SweepError, parse_vary
    from dualtele.config import base_dir_of, to_plain

    cfg = load(config, overrides)
    try:
        axes = [parse_vary(v) for v in varies]
        sw = Sweep(to_plain(cfg), axes, out, str(config), base_dir_of(cfg), analytic)
        sw.validate_points()
        if not no_progress and not as_json:
            click.echo(f"{len(sw.points)} points over {', '.join(a.label for a in axes)} -> {sw.csv_path}", err=True)
        try:
            summary = sw.run(workers=workers, progress=not no_progress)
        except KeyboardInterrupt:
            raise UserError(f"interrupted; finished points are in {sw.csv_path}: run the same command again to resume") from None
    except SweepError as e:
        raise UserError(str(e)) from None
    if as_json:
        click.echo(_json(summary))
        return
    click.echo(f"{summary['csv']}: {summary['points']} points ({summary['ran']} run now, "
               f"{summary['skipped_already_done']} already done) in {summary['wall_s']:.1f} s on {summary['workers']} "
               f"workers; {summary['stable']} stable, {summary['unstable']} unstable; map {summary['figure']}")
    if analytic:
        click.echo(f"  analysis agrees with the simulation at {summary['analytic_agrees_with_sim']} of "
                   f"{summary['analytic_compared']} points")


def register(cli) -> None:
    cli.add_command(passivity)
    cli.add_command(stability)
    cli.add_command(sweep)
