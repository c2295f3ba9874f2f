"""The `arena` command driven as a user drives it."""

from __future__ import annotations

import subprocess
import sys

from typer.testing import CliRunner

from arena.cli import app
from tests.command_line import in_process

runner = CliRunner()


def test_envs_lists_scenarios_roles_and_sizes() -> None:
    result = runner.invoke(app, ["envs"])
    assert result.exit_code == 0, result.output
    for text in ("covert-communication", "keep-away", "physical-deception", "predator-prey", "simple_tag_v3"):
        assert text in result.output
    prey_row = next(line for line in result.output.splitlines() if "agent_0" in line and "14" in line)
    assert "adversary" in prey_row  # predator-prey's prey is the paper's adversary


def test_configs_verify_passes_on_the_shipped_sets() -> None:
    result = runner.invoke(app, ["configs", "verify", "--envs", "keep-away,simple_crypto"])
    assert result.exit_code == 0, result.output
    assert "MISMATCH" not in result.output
    for name in ("keep-away", "covert-communication"):
        row = next(line for line in result.output.splitlines() if name in line)
        assert row.count(" ok ") == 2  # the shipped file and the regeneration from mpe2


def test_configs_verify_reports_a_mismatch(monkeypatch) -> None:
    import arena.configs as configs_module

    entries = configs_module.manifest()
    entries["keep-away"]["sha256"] = "0" * 64
    monkeypatch.setattr(configs_module, "manifest", lambda: entries)
    result = runner.invoke(app, ["configs", "verify", "--envs", "keep-away"])
    assert result.exit_code == 1
    assert "MISMATCH" in result.output


def test_unknown_scenario_is_one_line_without_traceback() -> None:
    completed = subprocess.run([sys.executable, "-m", "arena.cli", "configs", "verify", "--envs", "simple_line"],
                               capture_output=True, text=True, timeout=120)
    assert completed.returncode == 1
    assert completed.stderr.strip().count("\n") == 0
    assert "unknown scenario 'simple_line'" in completed.stderr and "predator-prey" in completed.stderr
    assert "Traceback" not in completed.stderr + completed.stdout


def test_console_script_is_installed() -> None:
    completed = subprocess.run(["arena", "--help"], capture_output=True, text=True, timeout=120)
    assert completed.returncode == 0 and "configs" in completed.stdout



def test_help_lists_every_command_without_importing_the_library() -> None:
    """Typer builds every command's options before parsing; `arena --help` must still import no part of the
    library above the engine (each command's settings module imports torch, pandas or matplotlib)."""
    import typer

    code = ("import sys\nsys.argv = ['arena', '--help']\nfrom arena.cli import main\ntry:\n    main()\n"
            "except SystemExit:\n    pass\n"
            "print('imported:', sorted(m for m in ('torch', 'pandas', 'matplotlib', 'scipy') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip().endswith("imported: []"), done.stdout + done.stderr
    for name in typer.main.get_command(app).commands:  # type: ignore[attr-defined]
        assert f" {name} " in done.stdout, name


def test_the_invoked_command_and_group_keep_their_options() -> None:
    for args, flags in ((["crossplay"], ["--configs", "--population", "--jobs"]),
                        (["zoo", "train"], ["--batch", "--jobs", "--work"]), (["zoo", "list"], ["--zoo"])):
        shown = in_process(*args, "--help")
        assert shown.returncode == 0 and all(flag in shown.stdout for flag in flags), (args, shown.stdout)
