"""The import graph is a DAG of layers: arena (physics, scenarios, configs, envs, files, settings) < agents <
tournaments < results. Only the command line (the arena/cli package and its display, arena/display.py) reaches upward,
and it imports inside each command, so that importing the engine or the CLI module stays light."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ["arena", "agents", "tournaments", "results"]
COMMAND_LINE = {*(p.relative_to(ROOT) for p in (ROOT / "arena" / "cli").glob("*.py")), Path("arena/display.py")}


def imported_packages(path: Path) -> set[str]:
    """The first-party packages a module imports anywhere in it (top level, functions, TYPE_CHECKING)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
    return found & set(LAYERS)


@pytest.mark.parametrize("package", LAYERS)
def test_no_module_imports_a_layer_above_its_own(package) -> None:
    allowed = set(LAYERS[: LAYERS.index(package) + 1])
    wrong = {str(path.relative_to(ROOT)): sorted(imported_packages(path) - allowed)
             for path in sorted((ROOT / package).rglob("*.py")) if path.relative_to(ROOT) not in COMMAND_LINE}
    assert not {module: above for module, above in wrong.items() if above}


def loaded_after(statement: str, modules: tuple[str, ...]) -> list[str]:
    code = f"import sys; {statement}; print([m for m in {modules!r} if m in sys.modules])"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return ast.literal_eval(done.stdout.strip())


def test_the_engine_loads_no_learner_tournament_report_or_plotting() -> None:
    heavy = ("agents", "tournaments", "results", "matplotlib", "pandas", "typer", "mpe2", "pettingzoo", "onnx",
             "onnxruntime")
    assert loaded_after("import arena.envs, arena.configs, arena.files", heavy) == []


def test_the_command_line_module_imports_its_commands_lazily() -> None:
    assert loaded_after("import arena.cli", ("agents", "tournaments", "results", "torch", "matplotlib", "onnx",
                                             "onnxruntime")) == []


def test_our_own_checkpoints_play_without_loading_onnx() -> None:
    statement = ("from tournaments.population import load_population; from tournaments.crossplay import plan; "
                 "[m.team('normal') for m in load_population(['zoo'])]")
    assert loaded_after(statement, ("onnx", "onnxruntime")) == []



def runtime_nodes(tree: ast.AST) -> list[ast.AST]:
    """Every node but those under `if TYPE_CHECKING:`, which never run."""
    found, stack = [], [tree]
    while stack:
        node = stack.pop()
        found.append(node)
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            stack.extend(node.orelse)
        else:
            stack.extend(ast.iter_child_nodes(node))
    return found


def module_imports(path: Path) -> set[str]:
    """The first-party modules a module imports when it runs, lazy imports included (`from a.b import c` is
    a.b.c where that is a module, else a.b)."""
    found = set()
    for node in runtime_nodes(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [f"{node.module}.{alias.name}" if (ROOT / Path(*f"{node.module}.{alias.name}".split(".")))
                     .with_suffix(".py").is_file() else node.module for alias in node.names]
        found |= {name for name in names if name.split(".")[0] in LAYERS}
    return found


def test_no_two_modules_import_each_other_even_lazily() -> None:
    """A lazy import is still a circle: the two modules cannot be understood or changed apart. A package and
    its own submodules (a registry and its members) are the exception."""
    modules = {".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): path
               for package in LAYERS for path in (ROOT / package).rglob("*.py")}
    graph = {name: module_imports(path) & set(modules) - {name} for name, path in modules.items()}
    circles = sorted((a, b) for a, imported in graph.items() for b in imported
                     if a < b and a in graph.get(b, ()) and not b.startswith(f"{a}."))
    assert circles == []
