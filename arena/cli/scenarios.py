"""`arena envs` and `arena configs`: the scenarios and their fixed configuration sets."""

from __future__ import annotations

import typer

from arena.cli.application import EnvsOption, app, configs_app, fail, one_line_errors, scenario_names


@app.command()
def envs() -> None:
    """List the scenarios: agents in mpe2 order, their roles, observation and action sizes."""
    from arena.display import print_scenarios

    print_scenarios()


@configs_app.command("verify")
def configs_verify(envs: EnvsOption = "all") -> None:
    """Check the shipped sets against their manifest hashes, then regenerate them from mpe2 and compare."""
    from arena.configs.reference import verify
    from arena.display import print_config_checks

    with one_line_errors():
        checks = verify(scenario_names(envs))
    failures = print_config_checks(checks)
    if failures:
        fail(f"{failures} check(s) failed: the configuration sets do not match their hashes")


@configs_app.command("build")
def configs_build(envs: EnvsOption = "all") -> None:
    """Maintainers only: regenerate the shipped sets from the installed mpe2 and rewrite the manifest."""
    from arena.configs.reference import build_package_data

    for name, entry in build_package_data(tuple(scenario_names(envs))).items():
        typer.echo(f"{name}: {entry['count']} configurations, sha256 {entry['sha256']}")
