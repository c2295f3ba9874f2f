"""The `arena` command line. Each command imports what it needs inside itself, so `arena --help` stays fast and
the package's lower layers never import the upper ones."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, NoReturn

import typer

if TYPE_CHECKING:
    from rich.console import Console

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="Robustness evaluation and tournaments for multi-agent RL on the particle worlds (M3DDPG).")
configs_app = typer.Typer(no_args_is_help=True, help="The fixed 2500-configuration evaluation sets.")
app.add_typer(configs_app, name="configs")

EnvsOption = Annotated[
    str, typer.Option("--envs", help="'all' or a comma-separated list of scenario names or mpe2 ids.")]


def fail(message: str) -> NoReturn:
    """One line on stderr and exit status 1: errors a user can act on, never a traceback."""
    typer.secho(f"error: {message}", err=True, fg=typer.colors.RED)
    raise typer.Exit(1)


def console() -> Console:
    """A rich console that does not squeeze tables when output goes to a pipe or a CI log."""
    from rich.console import Console

    plain = Console()
    return plain if plain.is_terminal else Console(width=140)


def scenario_names(envs: str) -> list[str]:
    from arena.scenarios import parse_list

    try:
        return parse_list(envs)
    except ValueError as error:
        fail(str(error))


@app.command()
def envs() -> None:
    """List the scenarios: agents in mpe2 order, their roles, observation and action sizes."""
    from rich.table import Table

    from arena.scenarios import NAMES, SCENARIOS

    table = Table(title="Scenarios (mpe2 1.1, continuous actions, 25 steps)")
    for column in ("scenario", "mpe2 id", "agent", "role", "obs", "act"):
        table.add_column(column)
    for name in NAMES:
        spec = SCENARIOS[name]
        for i, agent in enumerate(spec.agents):
            first = i == 0
            table.add_row(name if first else "", spec.mpe2_id if first else "", agent, spec.role(agent),
                          str(spec.obs_dims[i]), str(spec.act_dim), end_section=i == spec.num_agents - 1)
    console().print(table)


@configs_app.command("verify")
def configs_verify(envs: EnvsOption = "all") -> None:
    """Check the shipped sets against their manifest hashes, then regenerate them from mpe2 and compare."""
    from rich.table import Table

    from arena.configs import ConfigSetError, load, manifest
    from arena.configs.reference import generate

    names = scenario_names(envs)
    try:
        entries = manifest()
    except ConfigSetError as error:
        fail(str(error))
    table = Table(title="Configuration sets")
    for column in ("scenario", "configs", "sha256 (manifest)", "shipped file", "regenerated from mpe2"):
        table.add_column(column)
    failures = 0
    for name in names:
        expected = str(entries.get(name, {}).get("sha256", ""))
        try:
            shipped = load(name)
            shipped_ok, count = shipped.sha256 == expected, len(shipped)
        except ConfigSetError as error:
            shipped_ok, count = False, 0
            typer.secho(f"{name}: {error}", err=True, fg=typer.colors.RED)
        regenerated = generate(name, int(entries.get(name, {}).get("count", count) or 0))
        regenerated_ok = regenerated.sha256 == expected
        failures += (not shipped_ok) + (not regenerated_ok)
        table.add_row(name, str(count), expected[:16] + "...", "ok" if shipped_ok else "MISMATCH",
                      "ok" if regenerated_ok else f"MISMATCH ({regenerated.sha256[:16]}...)")
    console().print(table)
    if failures:
        fail(f"{failures} check(s) failed: the configuration sets do not match their hashes")


@configs_app.command("build")
def configs_build(envs: EnvsOption = "all") -> None:
    """Maintainers only: regenerate the shipped sets from the installed mpe2 and rewrite the manifest."""
    from arena.configs.reference import build_package_data

    for name, entry in build_package_data(tuple(scenario_names(envs))).items():
        typer.echo(f"{name}: {entry['count']} configurations, sha256 {entry['sha256']}")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
