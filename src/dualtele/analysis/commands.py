"""CLI commands of the analysis: ``passivity``, ``stability``, ``sweep``, ``compare``."""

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


def _require_model(scheme: str, command: str, instead: str = ""):
    """analysis/models.py's require_model, its refusal as the command's user error."""
    from dualtele.analysis.models import NoLinearModel, require_model
    try:
        return require_model(scheme, command, instead)
    except NoLinearModel as e:
        raise UserError(str(e)) from None


@click.command()
@config_argument
@click.option("--w-min", type=float, default=None, help="lowest frequency [rad/s] (default 1e-3)")
@click.option("--w-max", type=float, default=None, help="highest frequency [rad/s] (default pi/Ts, the Nyquist frequency)")
@click.option("--plot", "--figure", "plot_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="write a PNG of the min eigenvalue against frequency here (default: no figure)")
@click.option("--no-plot", is_flag=True, hidden=True, help="no figure (the default; kept for old scripts)")
@click.option("--json", "as_json", is_flag=True, help="print the result as JSON")
@user_errors
def passivity(config: Path, overrides, w_min, w_max, plot_path, no_plot, as_json) -> None:
    """Is the 3-port network passive? Min eigenvalue of the Hermitian part of H(jw) (eqs. 26-35)."""
    from dualtele.analysis import passivity as P

    cfg = load(config, overrides)
    p = _require_model(cfg.scheme, "passivity").parameters(cfg)
    w_min = P.DEFAULT_W_MIN if w_min is None else w_min
    w_max = math.pi / p.Ts if w_max is None else w_max
    if not (math.isfinite(w_min) and math.isfinite(w_max) and 0 < w_min < w_max):
        raise UserError(f"frequency band must satisfy 0 < --w-min < --w-max, got [{w_min}, {w_max}] rad/s")
    res = P.analyse(p, w_min, w_max)
    fig = None
    if plot_path is not None and not no_plot:      # only where asked: never into the current folder unasked
        fig = plot_path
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
    click.echo(f"  figure: {fig}" if fig else "  figure: none (--plot FILE.png draws the min eigenvalue against w)")


BELIEVE = ("the sampled-data verdict is the one to believe for the running system: it is the exact linearisation "
           "of the loop the runner executes (sampling, one-tick latencies, the acceleration filter, the observers); "
           "the continuous one describes the ideal loop that the law approaches as Ts -> 0 with true forces")


@click.command()
@config_argument
@click.option("--sampled", is_flag=True,
              help="also analyse the exact linearised sampled-data loop (Ts, delay lines, filter, observers, substeps)")
@click.option("--simulate", is_flag=True,
              help="also judge the lock-step free response (a 0.1 s pulse on each master, then nothing)")
@click.option("--collocation", type=click.IntRange(8, 400), default=None,
              help="Chebyshev collocation points of the continuous spectral method (default: from the delays)")
@click.option("--solver", type=click.Choice(["auto", "dense", "sparse"]), default="auto",
              help="eigensolver of the sampled loop (auto: dense up to 400 states, else ARPACK)")
@click.option("--json", "as_json", is_flag=True, help="print the result as JSON")
@user_errors
def stability(config: Path, overrides, sampled, simulate, collocation, solver, as_json) -> None:
    """Is the closed loop (law + hands + environment) stable? Characteristic roots, optionally of
    the sampled loop as it runs, and the simulated free response."""
    from dualtele.analysis import stability as S
    from dualtele.analysis.models import linear_model

    cfg = load(config, overrides)
    if linear_model(cfg.scheme) is None:
        if sampled or not simulate:
            _require_model(cfg.scheme, "stability", "--simulate alone judges its free response, a simulation of any scheme")
        _free_response_only(config, cfg, as_json)
        return
    res = S.analyse(_require_model(cfg.scheme, "stability").parameters(cfg), N=collocation)
    d = res.to_dict()
    d["config"] = str(config)
    sa = fr = None
    if sampled:
        from dualtele.analysis.sampled_spectrum import analyse_sampled
        sa = analyse_sampled(cfg, solver=solver)
        d["sampled"] = sa.to_dict()
        d["verdicts_differ"] = sa.stable != res.stable
        if d["verdicts_differ"]:
            d["believe"] = "sampled"
    if simulate:
        from dualtele.analysis.freeresponse import free_response
        fr = free_response(cfg)
        d["free_response"] = fr
        ref = sa.stable if sa is not None else res.stable
        d["agrees"] = None if fr["verdict"] == "undecided" else (fr["verdict"] == "stable") == ref
    if as_json:
        click.echo(_json(d))
        return
    _print_continuous(config, res)
    if sa is not None:
        _print_sampled(sa)
        if sa.stable != res.stable:
            click.echo(f"  -> the continuous and sampled verdicts DIFFER; {BELIEVE}")
    if fr is not None:
        _print_free(fr, d["agrees"], "sampled" if sa is not None else "continuous")


def _free_response_only(config, cfg, as_json: bool) -> None:
    """`stability --simulate` of a scheme without a linear model: its free response alone."""
    from dualtele.analysis.freeresponse import free_response
    from dualtele.schemes.registry import name_of
    fr = free_response(cfg)
    if as_json:
        click.echo(_json({"config": str(config), "scheme": name_of(cfg.scheme), "linear_model": None,
                          "free_response": fr, "agrees": None}))
        return
    click.echo(f"{config}: the {name_of(cfg.scheme)} scheme declares no linear model: no characteristic roots, "
               f"its simulated free response only (docs/stability.md)")
    _print_free(fr, None, "")


def _print_continuous(config, res) -> None:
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


def _print_sampled(sa) -> None:
    click.echo(f"sampled loop (Ts = {sa.Ts:g} s, delay lines {sa.ticks['n1']}/{sa.ticks['n2']}/{sa.ticks['n3']} ticks): "
               f"{'STABLE' if sa.stable else 'UNSTABLE'}, spectral radius {sa.spectral_radius:.8f}, "
               f"margin {sa.margin:.4g} 1/s")
    for m in sa.modes[:4]:
        click.echo(f"  mode {m.rate:+.4f} 1/s at {m.freq_hz:.3g} Hz (|lambda| = {m.modulus:.8f})")
    click.echo(f"  {sa.states} states, {sa.solver}; built in {sa.build_s:.2f} s, solved in {sa.solve_s:.2f} s")
    for n in sa.notes:
        click.echo(f"  note: {n}")


def _print_free(fr, agrees, against: str) -> None:
    g = fr["growth_rate"]
    rate = (f"growth rate {g:+.4f} 1/s, 95% interval [{fr['growth_lo']:+.4f}, {fr['growth_hi']:+.4f}]"
            if g is not None else "no rate fitted")
    runs = ", ".join(f"{r:g}" for r in fr["runs_s"])
    click.echo(f"free response (pulse on each master, runs of {runs} s): {fr['verdict'].upper()}; {rate}; "
               f"{fr.get('reason', '')}")
    if agrees is not None:
        click.echo(f"  -> {'agrees' if agrees else 'DISAGREES'} with the {against} analysis")


@click.command()
@config_argument
@click.option("--vary", "varies", multiple=True, required=True, metavar="KEY=SPEC",
              help="a swept key: start:stop:step (inclusive) or a,b,c; d1/d2/d3 mean delays.d1/..., d all three "
                   "delays at once; scheme=paper,wave compares schemes (repeatable)")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="sweep folder: sweep.csv (one row per point, appended as points finish), map.png, sweep.json")
@click.option("--analytic", is_flag=True,
              help="also run the continuous and sampled stability analyses and the passivity test at every point")
@click.option("--overwrite", is_flag=True,
              help="start afresh: replace the sweep already in --out (a resume refuses one of another base config)")
@click.option("--workers", type=click.IntRange(1, 256), default=None,
              help="local threads of the batched runner, or processes (default: all cores)")
@click.option("--backend", "kind", type=click.Choice(["batch", "processes"]), default="batch", show_default=True,
              help="batch: many points' runs stepped together in one compiled loop (points it does not cover run "
                   "in processes); processes: every run on its own in a process pool")
@click.option("--cluster", default=None, metavar="ADDRESS",
              help="run the points on a Dask distributed scheduler, e.g. tcp://scheduler:8786 (default: local processes)")
@click.option("--no-progress", is_flag=True, help="no progress bar")
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
@user_errors
def sweep(config: Path, overrides, varies, out, analytic, overwrite, workers, kind, cluster, no_progress,
          as_json) -> None:
    """Free-response verdicts and scenario objectives over a parameter grid (resumable; parallel)."""
    from dualtele.analysis.backends import make_backend
    from dualtele.analysis.grid import SweepError, parse_vary
    from dualtele.analysis.sweep import Sweep
    from dualtele.config import base_dir_of, to_plain

    cfg = load(config, overrides)
    try:
        axes = [parse_vary(v) for v in varies]
        sw = Sweep(to_plain(cfg), axes, out, str(config), base_dir_of(cfg), analytic, tuple(overrides))
        if not overwrite:
            sw.check_resume()               # before anything is built or started
        sw.validate_points()
        backend = make_backend(cluster, workers, kind)
        if not no_progress and not as_json:
            click.echo(f"{len(sw.points)} points over {', '.join(a.label for a in axes)} -> {sw.csv_path} "
                       f"({backend.name}, {backend.workers} workers)", err=True)
        try:
            summary = sw.run(progress=not no_progress, backend=backend, overwrite=overwrite)
        except KeyboardInterrupt:
            raise UserError(f"interrupted; finished points are in {sw.csv_path}: run the same command again to resume") from None
    except SweepError as e:
        raise UserError(str(e)) from None
    if as_json:
        click.echo(_json(summary))
        return
    click.echo(f"{summary['csv']}: {summary['points']} points ({summary['ran']} run now, "
               f"{summary['skipped_already_done']} already done) in {summary['wall_s']:.1f} s on {summary['workers']} "
               f"{summary['backend']} workers; free response: {summary['stable']} stable, {summary['unstable']} "
               f"unstable, {summary['undecided']} undecided; map {summary['figure']}")
    if summary["failed"]:
        click.echo(f"  {summary['failed']} points failed (retried on resume): {summary['failures'][0]}")
    if analytic:
        for name in ("sampled", "continuous"):
            click.echo(f"  {name} analysis agrees with the free response at {summary[f'{name}_agrees_with_free_response']}"
                       f" of {summary[f'{name}_compared']} decided points")


@click.command()
@config_argument
@click.option("--schemes", "schemes", default="paper,direct,wave,tdpa", show_default=True,
              help="the control schemes to run, comma-separated (docs/schemes.md)")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="comparison folder: compare.md (the table), compare.json, <objective>.png, <scheme>/ run folders")
@click.option("--overwrite", is_flag=True, help="replace a comparison already in --out")
@click.option("--workers", type=click.IntRange(1, 256), default=None, help="local processes (default: all cores)")
@click.option("--no-free-response", is_flag=True, help="skip the free-response stability verdict of each scheme")
@click.option("--no-progress", is_flag=True, help="no progress bar")
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
@user_errors
def compare(config: Path, overrides, schemes, out, overwrite, workers, no_free_response, no_progress, as_json) -> None:
    """Run CONFIG under several control schemes and compare them (table, figures, compare.json)."""
    from dualtele.analysis.compare import CompareError, compare as run_compare, parse_schemes

    cfg = load(config, overrides)
    try:
        names = parse_schemes(schemes)
        summary = run_compare(cfg, str(config), names, out, workers, overwrite, not no_progress and not as_json,
                              not no_free_response)
    except CompareError as e:
        raise UserError(str(e)) from None
    except KeyboardInterrupt:
        raise UserError(f"interrupted; the finished schemes' run folders are in {out}") from None
    if as_json:
        click.echo(_json({k: v for k, v in summary.items() if k != "table_markdown"}))
        return
    click.echo(_narrow_table(summary))
    click.echo(f"{out}: {len(names)} schemes in {summary['wall_s']:.1f} s on {summary['workers']} processes; "
               f"the full table (every objective, forces, energies) in {summary['table']}, compare.json, "
               f"{len(summary['figures'])} figures")


def _narrow_table(summary: dict) -> str:
    """The few key columns of the comparison, aligned for a terminal (compare.md has them all)."""
    from dualtele.io.compare_figures import free_response_cell, free_response_notes
    def g(v) -> str:
        return "-" if v is None else f"{v:.3g}"
    head = ("scheme", "free response (1/s)", "within limits", "NRMSE x_s", "NRMSE F_e", "peak F_e [N]")
    rows, failed = [], []
    for name in summary["schemes"]:
        e = summary["results"][name]
        if "error" in e:
            failed.append(f"{name}: failed: {e['error']}")
            continue
        rate = free_response_cell(e.get("free_response"), short=True)
        rows.append((name, rate, "yes" if e["within_limits"] else "no", g(e["nrmse"]["x_s"]), g(e["nrmse"]["F_e"]),
                     g(e["peak_force_N"]["F_e"])))
    w = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)).rstrip() for r in [head, *rows]]
    notes = [f"free response: {n}" for n in free_response_notes(list(summary["results"].values()))]
    return "\n".join(lines + failed + notes)


def register(cli) -> None:
    cli.add_command(passivity)
    cli.add_command(stability)
    cli.add_command(sweep)
    cli.add_command(compare)
