"""`arena import onnx` and `arena export onnx`: teams trained elsewhere into the arena, ours out of it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from arena.cli.application import app, export_app, one_line_errors
from arena.settings import options_from

import_app = typer.Typer(no_args_is_help=True, help="Bring teams trained elsewhere into the arena as checkpoints.")
app.add_typer(import_app, name="import")
IMPORT_SETTINGS = "agents.onnx_import:ImportSettings"


def model_files(given: list[str]) -> dict[str, Path]:
    """['adversary_0=a.onnx', 'normal=team.onnx'] -> {agent or side: path}; a usage error otherwise."""
    models: dict[str, Path] = {}
    for item in given:
        key, sep, path = item.partition("=")
        if not sep or not key or not path:
            raise typer.BadParameter(f"must be NAME=PATH.onnx, got {item!r}", param_hint="--agent")
        if key in models:
            raise typer.BadParameter(f"{key} is given twice", param_hint="--agent")
        models[key] = Path(path)
    return models


@import_app.command("onnx")
@options_from(settings=IMPORT_SETTINGS)
def import_onnx(
    env: Annotated[str, typer.Option("--env", help="Scenario: a paper name or an mpe2 id.")],
    agent: Annotated[list[str], typer.Option("--agent", help="NAME=PATH.onnx: the model of an agent, or of a side "
                                                             "(NAME normal or adversary); repeatable.")],
    algo: Annotated[str, typer.Option("--algo", help="The team's algorithm label, shown in tables and figures.")],
    out: Annotated[Path, typer.Option("--out", help="The checkpoint directory to write.")],
    *, settings: dict[str, Any],
) -> None:
    """Turn ONNX actors trained elsewhere into a checkpoint that cross-play and disruption take like ours.

    Plain MLPs become stacked weights (native speed); other graphs are checked and played by onnxruntime.
    """
    from agents.onnx_import import ImportSettings
    from agents.onnx_import import import_onnx as write_import

    models = model_files(agent)
    with one_line_errors():
        checkpoint = write_import(env, models, algo, out, ImportSettings(**settings))
    played = "ONNX graphs in onnxruntime" if checkpoint.models else "stacked weights"
    typer.echo(f"imported {algo} for {checkpoint.spec.name}: {len(models)} model(s), played as {played} "
               f"-> {checkpoint.path}")


@export_app.command("onnx")
def export_onnx(
    checkpoint: Annotated[Path, typer.Argument(help="A checkpoint directory.")],
    out: Annotated[Path, typer.Option("--out", help="Folder for the models and layout.json.")],
) -> None:
    """Write each actor of a checkpoint as an ONNX model, with layout.json describing inputs and outputs."""
    from agents.onnx_export import export_onnx as write_export

    with one_line_errors():
        files = write_export(checkpoint, out)
    typer.echo(f"{len(files) - 1} actors and {files[-1].name} -> {out}")
