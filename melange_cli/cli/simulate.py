"""The ``melange simulate`` click command (registered in cli.py with ``cli.add_command(simulate)``).

Heavy imports (numba kernels, xarray, matplotlib) happen inside the command body.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from pathlib import Path

import click

from ..errors import MelangeError


@click.command("simulate")
@click.argument("run_toml", required=False, type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False),
    help="Run file (netCDF) to write; rewritten atomically at every snapshot.",
)
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False),
    help="Directory for force.png (F/W vs days), views.png (side/top, speed), summary.json, log.txt.",
)
@click.option(
    "--resume",
    type=click.Path(dir_okay=False),
    help="Continue the run in this run file from its last snapshot (written back to it unless -o).",
)
@click.option(
    "--speedup",
    type=float,
    default=None,
    help="Terminus speed-up factor (overrides [protocol] speedup); the summary reports the "
    "inertial number and warns beyond 1e-3.  The water drag stays the real one unless "
    "[protocol] speedup_scales_drag = true.",
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="SECTION.KEY=VALUE",
    help="Override one configuration key (repeatable), e.g. --set protocol.duration_days=20.  "
    "On --resume it changes the run from its last snapshot on (not [run], [particles], "
    "[geometry]); the run file records the new value.",
)
@click.option(
    "--export-lammps",
    "lammps_dir",
    type=click.Path(file_okay=False),
    help="With --resume: write the push that --resume would run (with the --set changes) as a LAMMPS "
    "deck, DIR/in.melange and DIR/data.melange, and run nothing; sphere contacts only.  Run it in DIR "
    "with `mpirun -np 4 lmp -in in.melange` (pip install 'lammps[mpi]').",
)
@click.option(
    "--checkpoint-minutes",
    type=click.FloatRange(min=0.0),
    default=15.0,
    show_default=True,
    help="Also write the restart state to the run file after this much wall time without a write "
    "(0: only at the snapshots), so a run killed outright (SIGKILL, a node lost) loses at most this.",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing output file (refused otherwise).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.pass_context
def simulate(
    ctx,
    run_toml,
    output,
    plot_dir,
    resume,
    speedup,
    settings,
    lammps_dir,
    checkpoint_minutes,
    overwrite,
    as_json,
):
    """3-D DEM of cubic icebergs pushed by an advancing terminus (paper §1.4, §3.4-3.5).

    \b
    RUN_TOML is a run configuration (config/simulate/*.toml; every key of Table 1 is an option, an
    unknown key is an error).  Protocol: three batches deposited and settled under gravity and
    buoyancy, end wall removed, terminus pushed at 43.2 m/day (x --speedup) for 16 days.
    Units: lengths m, time s (series also in terminus-equivalent days), forces per width N/m.

    \b
    The run file holds time series of F/W on the terminus, H0 (80 m sampling cylinders, icebergs
    within 200 m of the terminus), phi(x) on 67 m intervals and phi0, melange length, kinetic
    energy, max overlap and inertial number; particle snapshots; the full config and version; and
    the restart state for --resume.  The summary gives steady-state F/W and H0 (mean and range
    over days 5-15), phi0, and F/W divided by Eq. 5 at the measured phi0 and H0,
    F/W = 1/2 rho_i (1 - rho_i/rho_w) g phi0 H0^2.  A LAMMPS-style log (input, neighbour-list
    counts incl. dangerous builds, timing per section, guards) goes to stderr, and so does the
    progress: a line per simulated day of the push (F/W, H0, phi0, largest overlap, wall time and
    the time left), and per batch and phase (at least once a minute) before it.  The summary
    gives the contact overlaps (median, 95th percentile, max, fractions of the radius) of the
    settled pile and at the end; [contact] regime = "soft" accepts Table 1's deep overlaps.
    SIGTERM (a batch system's time limit) or Ctrl-C stops the run at its next force sample with its
    state written (exit 128 + the signal); --resume continues from that step exactly.  A run killed
    outright resumes from its last write: a snapshot, or the restart state written every
    --checkpoint-minutes of wall time.

    \b
    Example:
      melange templates small_demo.toml -o .   # the shipped run configs (config/simulate/ in a clone)
      melange simulate small_demo.toml -o demo.nc --plot demo/
      melange simulate paper_thick_rugged.toml -o rugged.nc --speedup 100 --json
      melange simulate --resume demo.nc
      melange simulate --resume demo.nc --export-lammps demo_lammps/ --set protocol.duration_days=1
    """
    from ..io.records import dumps, write_json
    from ..io.simrun import plot_force, plot_views

    quiet = bool(ctx.obj and ctx.obj.get("quiet", 0) > 0) if isinstance(ctx.obj, dict) else False
    try:
        if resume and run_toml:
            raise MelangeError("give either RUN.toml or --resume RUN.nc, not both")
        if not resume and not run_toml:
            raise MelangeError("give a run configuration RUN.toml (or --resume RUN.nc)")
        if lammps_dir:
            _export_lammps(resume, lammps_dir, settings, output, plot_dir, speedup, overwrite, quiet)
            return
        run, out = _new_or_resumed_run(
            run_toml, resume, output, plot_dir, speedup, settings, overwrite, quiet
        )
        run.checkpoint_s = 60.0 * checkpoint_minutes if checkpoint_minutes > 0 else None
        for w in run.warnings:
            click.echo(f"warning: {w}", err=True)
        with _stop_on_signals(run) as caught:
            summary = run.run()
        if run.stopped:
            where = f"day {run.days:.2f} of the push" if math.isfinite(run.days) else run.st["phase"]
            click.echo(
                f"{out}: stopped by {signal.Signals(caught[0]).name} at {where}, its state kept; "
                f"continue with: melange simulate --resume {out}",
                err=True,
            )
            ctx.exit(128 + caught[0])
        if not quiet:
            click.echo(run.log_text(), err=True)
        if plot_dir:
            d = Path(plot_dir)
            d.mkdir(parents=True, exist_ok=True)
            rec = run.record()
            plot_force(rec, d / "force.png")
            plot_views(rec, d / "views.png")
            write_json(d / "summary.json", summary, overwrite=True)
            (d / "log.txt").write_text(run.log_text())
        if as_json:
            click.echo(dumps(summary))
        elif not quiet and "F_W_mean" in summary:
            click.echo(
                f"{out}: steady F/W = {summary['F_W_mean']:.3e} N/m "
                f"[{summary['F_W_min']:.3e}, {summary['F_W_max']:.3e}], H0 = {summary['H0_mean']:.1f} m, "
                f"phi0 = {summary['phi0_mean']:.2f}, F/W / Eq.5 = {summary['F_W_over_eq5']:.2f} "
                f"(terminus stress ratio F/G {summary['terminus_stress_ratio']:.2f}, "
                f"glaciostatic G / Eq.5 {summary['glacio_over_eq5']:.2f}); contact overlaps at the end: "
                f"median {summary['overlap_end']['median']:.2f}, 95 % {summary['overlap_end']['p95']:.2f}, "
                f"max {summary['overlap_end']['max']:.2f} x radius",
                err=True,
            )
    except MelangeError as exc:
        raise click.ClickException(str(exc)) from None


def _new_or_resumed_run(run_toml, resume, output, plot_dir, speedup, settings, overwrite, quiet):
    """The run to step, from RUN.toml or from --resume RUN.nc, and the run file it writes."""
    from ..io.records import check_output
    from ..io.simrun import read_run, write_run
    from ..simulate.config import load, parse_settings
    from ..simulate.protocol import Run

    if resume:
        if speedup is not None:
            raise MelangeError("--speedup cannot change a run being resumed", resume)
        out = Path(output or resume)
        if output:
            check_output(out, overwrite)
        over = parse_settings(settings, resuming=True)
        rec = read_run(resume)
        _say_if_compiling(rec["config"]["particles"]["shape"], quiet)
        run = Run.from_record(rec, writer=lambda r: write_run(out, r), overrides=over)
        run.progress = _ProgressLines(quiet).update
    else:
        if not output:
            raise MelangeError("give the run file to write with -o/--output")
        out = Path(output)
        check_output(out, overwrite)
        if plot_dir and Path(plot_dir).exists() and not Path(plot_dir).is_dir():
            raise MelangeError("--plot must be a directory", plot_dir)
        over = parse_settings(settings)
        if speedup is not None:
            over["protocol.speedup"] = speedup
        cfg = load(run_toml, over)
        _say_if_compiling(cfg.particles.shape, quiet)
        first = [True]

        def writer(r):
            write_run(out, r, overwrite=overwrite or not first[0])
            first[0] = False

        run = Run(cfg, writer=writer, progress=_ProgressLines(quiet).update)
    return run, out


@contextlib.contextmanager
def _stop_on_signals(run):
    """While the run steps, SIGTERM (a batch system's time limit) and SIGINT (Ctrl-C) ask it to stop
    at its next force sample with its restart state written; yields the list the signal lands in."""
    caught: list[int] = []

    def ask(signum, frame):
        caught.append(signum)
        run.request_stop()

    wanted = (signal.SIGTERM, signal.SIGINT)
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return
    before = {s: signal.signal(s, ask) for s in wanted}
    try:
        yield caught
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)


def _export_lammps(resume, folder, settings, output, plot_dir, speedup, overwrite, quiet) -> None:
    """``--export-lammps DIR``: the deck of the push ``--resume`` would run, written whole."""
    from ..io.lammps_deck import check_deck_dir, write_deck
    from ..io.simrun import read_run
    from ..simulate.config import apply_overrides, from_dict, parse_settings
    from ..simulate.lammps_export import DATA_NAME, DECK_NAME, RUN_COMMAND, export_deck

    if not resume:
        raise MelangeError("--export-lammps exports a run file's state: give it with --resume RUN.nc")
    if output or plot_dir or speedup is not None:
        raise MelangeError(
            "--export-lammps writes a deck and runs nothing: drop -o, --plot and --speedup "
            "(--set protocol.speedup=S changes the speed-up)"
        )
    check_deck_dir(folder, overwrite)
    over = parse_settings(settings, resuming=True)
    rec = read_run(resume)
    if rec["restart"] is None:
        raise MelangeError("the run file holds no restart state", resume)
    cfg = from_dict(apply_overrides(rec["config"], over), resume)
    try:
        deck = export_deck(cfg, rec["restart"], source=Path(resume).name)
    except MelangeError as exc:
        raise MelangeError(exc.message, exc.path or resume) from None
    paths = write_deck(folder, {DECK_NAME: deck.deck, DATA_NAME: deck.data}, overwrite=overwrite)
    if not quiet:
        click.echo(
            f"wrote {paths[0]} and {paths[1]}: {deck.n_atoms} spheres, {deck.n_bulges} bulge blocks, "
            f"{deck.steps} steps; run it with: cd {folder} && {RUN_COMMAND}",
            err=True,
        )


# a first run's compile of its kernels (s), cold cache, 2-core machine (benchmarks/bench_compile.py)
COMPILE_S = {"sphere": 70, "cube": 70, "box": 110}


def _say_if_compiling(shape: str, quiet: bool) -> None:
    """One line before a first run compiles the kernels of its contact mode (then cached)."""
    from ..simulate.kernels import step_kernels_cached

    if not quiet and not step_kernels_cached(shape == "box"):
        msg = f"simulate: compiling the simulator's kernels, first run only, ~{COMPILE_S[shape]} s"
        click.echo(msg, err=True)


class _ProgressLines:
    """Progress on stderr: a line when a batch, a phase or a simulated (terminus-equivalent) day of
    the push begins, and at least one a minute of wall time in between::

        simulate: push day 3 of 16: F/W 5.71e+07 N/m, H0 591 m, phi0 0.53, max overlap 0.41 r
        (wall 312 s, ~1450 s left)          <- one line
    """

    EVERY_S = 60.0  # wall seconds between lines of the same batch, phase or day

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.key = None
        self.last = -math.inf

    def update(self, p) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        key = (p.phase, int(p.days + 1e-9) if p.phase == "push" else p.batch)
        if key == self.key and now - self.last < self.EVERY_S:
            return
        self.key, self.last = key, now
        if p.phase == "push":
            where = f"push day {p.days:.3g} of {p.total_days:g}"
        elif p.phase == "done":
            where = f"done after {p.days:.3g} days"
        else:
            where = f"deposit batch {p.batch} of {p.batches}" if p.phase == "deposit" else "settle"
            where += f", t {p.time_s:.0f} s"
        left = ""
        if p.phase != "done" and math.isfinite(p.left_s):
            left = f", ~{p.left_s:.0f} s left" + (" in the push" if p.phase != "push" else "")
        click.echo(
            f"simulate: {where}: F/W {p.F_W:.3g} N/m, H0 {p.H0:.0f} m, phi0 {p.phi0:.2f}, max overlap "
            f"{p.max_overlap:.2f} r (wall {p.wall_s:.0f} s{left})",
            err=True,
        )


COMMANDS = (simulate,)
