"""The ``melange`` command line: the group, its options and the commands of each module.

Heavy imports happen inside the commands so that ``melange --help``, ``thickness`` and ``force``
start instantly.
"""

from __future__ import annotations

import logging

import click

from ..errors import MelangeError

log = logging.getLogger("melange_cli")


VERBOSE_HELP = "More log output: what each step does (repeatable: -vv debug and tracebacks)."


def _set_log_level(obj: dict) -> None:
    level = logging.WARNING - 10 * obj.get("verbose", 0) + 10 * obj.get("quiet", 0)
    logging.getLogger().setLevel(max(level, logging.DEBUG))


def _count_after_subcommand(ctx, param, value: int) -> None:
    """-v / -q given after the subcommand count like those before it."""
    if value and not ctx.resilient_parsing:
        obj = ctx.find_root().ensure_object(dict)
        obj[param.name] = obj.get(param.name, 0) + value
        _set_log_level(obj)


# command name -> the module of this package that defines it (in its COMMANDS); a command's
# module is imported when the command runs or help lists it, so a start pays for its own only
COMMAND_MODULES = {
    **dict.fromkeys(("register", "profile", "thickness", "force", "run"), "steps"),
    **dict.fromkeys(("check-config", "catalog", "summarize", "report", "templates"), "batch"),
    **dict.fromkeys(("termini-from-positions", "termini"), "termini"),
    "timeseries": "timeseries", "simulate": "simulate", "synth": "synth", "strips": "strips",
}


class MelangeGroup(click.Group):
    """Turns MelangeError (and unexpected errors) into one-line messages with exit code 1, and
    gives every command the group's -v/-q, so they work after the subcommand too. Commands
    named in ``modules`` (name -> module of this package) are loaded when first asked for."""

    def __init__(self, *args, modules: dict[str, str] | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.modules = dict(modules or {})

    def list_commands(self, ctx) -> list[str]:
        return sorted({*self.commands, *self.modules})

    def get_command(self, ctx, name: str) -> click.Command | None:
        if name not in self.commands and name in self.modules:
            import importlib

            for cmd in importlib.import_module(f"{__name__}.{self.modules[name]}").COMMANDS:
                if cmd.name not in self.commands:
                    self.add_command(cmd)
        return self.commands.get(name)

    def add_command(self, cmd: click.Command, name: str | None = None) -> None:
        if not any(p.name in ("verbose", "quiet") for p in cmd.params):
            opts = dict(count=True, expose_value=False, callback=_count_after_subcommand)
            cmd.params += [
                click.Option(["-v", "--verbose"], help=VERBOSE_HELP, **opts),
                click.Option(["-q", "--quiet"], help="Less log output (errors only).", **opts),
            ]
        super().add_command(cmd, name)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except MelangeError as exc:
            raise click.ClickException(str(exc)) from None
        except (click.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except KeyboardInterrupt:
            raise click.ClickException("interrupted; no output was written") from None
        except Exception as exc:
            if ctx.obj and ctx.obj.get("verbose", 0) > 1:
                raise
            msg = str(exc).splitlines()[0] if str(exc) else ""
            raise click.ClickException(
                f"unexpected error ({type(exc).__name__}: {msg}); run with -vv for details"
            ) from None


def _print_version(ctx, param, value) -> None:
    if not value or ctx.resilient_parsing:
        return
    from ..versions import library_versions, package_version

    click.echo(f"melange {package_version()}")
    click.echo(", ".join(f"{k} {v}" for k, v in library_versions().items() if v))
    ctx.exit()


@click.group(cls=MelangeGroup, modules=COMMAND_MODULES,
             context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--version", is_flag=True, expose_value=False, is_eager=True, callback=_print_version,
              help="Show the version of melange and of the libraries it runs on, and exit.")
@click.option("-v", "--verbose", count=True, help=VERBOSE_HELP)
@click.option("-q", "--quiet", count=True, help="Less log output.")
@click.pass_context
def cli(ctx, verbose, quiet):
    """Ice melange freeboard, thickness and buttressing force from DEM strips, laser scans and
    ICESat-2 tracks, and a discrete element model of melange (`simulate`).

    \b
    The pipeline (coordinates EPSG:3413 m, heights m, forces per width N/m, times UTC):
      register   strip vs mosaic on bedrock segments + geoid + tide -> REG.json
      profile    distance x elevation density, mode profile Z(x), Z0 -> PROFILE.nc
      thickness  H0 = Z0 / (1 - rho_i/rho_w) with bounds             -> THICK.json
      force      F/W = 1/2 rho_i (1 - rho_i/rho_w) g phi0 H0^2       -> FORCE.json
      run        all four in one pass over SOURCE, from a terminus config -> DIR/
  Batches: `catalog` (a folder of strips -> one CSV row each), `summarize` (catalogs by
    terminus state), `check-config`, `timeseries` (a year of scans -> Z0 against time).
    Also `simulate` (3-D DEM of cubic icebergs), `synth` (sample scenes with ground truth) and
    `report` (a folder of records -> one CSV row).

    \b
    Example (the bundled sample scene, see `make demo`):
      melange register STRIP.tif --mosaic MOSAIC.tif --rock rock.geojson \\
          --fjord fjord.geojson --geoid geoid.tif --tide tide.csv -o reg.json
      melange profile STRIP.tif --registration reg.json --terminus terminus.geojson \\
          --fjord fjord.geojson --seaward 312000,-2579000 -o profile.nc --plot profile.png
      melange thickness profile.nc -o thick.json
      melange force thick.json --json
    """
    ctx.ensure_object(dict)
    ctx.obj["verbose"], ctx.obj["quiet"] = verbose, quiet
    logging.basicConfig(format="%(levelname)s %(message)s")
    _set_log_level(ctx.obj)


def main() -> None:
    """Console-script entry point."""
    import os

    # GDAL's block cache defaults to 5 % of RAM; windowed reads need far less.
    os.environ.setdefault("GDAL_CACHEMAX", "256")
    # numba's OpenMP threads sleep rather than spin when idle (a shared machine is many times
    # slower otherwise; measured up to 50x on an oversubscribed 2-core machine).
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from ..versions import warm_package_version

    warm_package_version()
    cli(prog_name="melange")


