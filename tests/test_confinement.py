"""Paths read from disk stay inside the folders they name: a checkpoint's files, a population folder's search, the
zoo manifest's members and the configuration manifest's files cannot lead elsewhere through `..` or symlinks."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from agents.checkpoint import CheckpointError, load_checkpoint
from agents.model_zoo import ZooError, add_member, checkpoints, verify, write_manifest
from agents.training import untrained_checkpoint
from arena import configs
from arena.cli import app
from arena.configs import ConfigSetError, load_set
from tournaments.population import PopulationError, find_checkpoints, load_population


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    """A valid checkpoint, outside every folder the tests search."""
    path = untrained_checkpoint(tmp_path_factory.mktemp("outside") / "ka", "keep-away")
    (path / "curve.csv").write_text("episodes,reward_normal_team,reward_adversary_team\n1,0.0,0.0\n")
    return path


@pytest.mark.parametrize("linked", ["meta.json", "weights.safetensors"])
def test_a_checkpoint_file_linked_from_outside_is_refused(original, tmp_path, linked) -> None:
    checkpoint = tmp_path / "ckpt"
    checkpoint.mkdir()
    for name in ("meta.json", "weights.safetensors"):
        if name == linked:
            (checkpoint / name).symlink_to(original / name)
        else:
            shutil.copy(original / name, checkpoint / name)
    with pytest.raises(CheckpointError, match=rf"{linked}: a symlink to .*outside the checkpoint directory"):
        load_checkpoint(checkpoint)
    (tmp_path / "named").symlink_to(original)  # a directory the user names through a link is theirs to name
    assert load_checkpoint(tmp_path / "named").sha256 == load_checkpoint(original).sha256


def test_a_population_search_stays_in_its_folder(original, tmp_path) -> None:
    folder = tmp_path / "teams"
    shutil.copytree(original, folder / "a")
    (folder / "inside").symlink_to(folder / "a")  # leads back inside: found once, as "a"
    (folder / ".a.1f2e.partial").mkdir()  # a checkpoint being written: hidden, skipped
    shutil.copy(original / "meta.json", folder / ".a.1f2e.partial" / "meta.json")
    assert find_checkpoints(folder) == [folder / "a"]
    (folder / "sub").mkdir()
    (folder / "sub" / "escape").symlink_to(original)
    with pytest.raises(PopulationError, match=r"sub/escape is a symlink to .* outside"):
        load_population([folder])
    done = CliRunner().invoke(app, ["crossplay", "--envs", "keep-away", "--population", str(folder), "--out",
                                    str(tmp_path / "out"), "--cache", str(tmp_path / "cache")])
    assert done.exit_code == 1 and "error: population path" in done.output and "symlink" in done.output
    assert "Traceback" not in done.output and not (tmp_path / "out").exists()


def test_zoo_members_stay_in_the_zoo(original, tmp_path) -> None:
    zoo = tmp_path / "zoo"
    entry = add_member(original, "keep-away/maddpg/seed-0", "zoo", "arena train ...", zoo)
    member = zoo / entry.path
    (member / "weights.safetensors").unlink()
    (member / "weights.safetensors").symlink_to(original / "weights.safetensors")
    assert any("outside the checkpoint directory" in problem for problem in verify(zoo))
    for path in ("../outside", "keep-away/../../outside", str(original)):
        write_manifest([replace(entry, path=path)], zoo)
        with pytest.raises(ZooError, match="plain relative path"):
            checkpoints(zoo=zoo)


def test_the_configuration_manifest_names_files_in_its_folder(tmp_path) -> None:
    data = tmp_path / "data"
    shutil.copytree(configs.data_dir(), data)
    manifest = json.loads((data / "manifest.json").read_text())
    assert load_set(data, "keep-away").sha256 == manifest["keep-away"]["sha256"]
    shutil.copy(data / "keep-away.npz", tmp_path / "keep-away.npz")
    for file in ("../keep-away.npz", str(tmp_path / "keep-away.npz"), "link.npz"):
        (data / "link.npz").unlink(missing_ok=True)
        (data / "link.npz").symlink_to(tmp_path / "keep-away.npz")
        (data / "manifest.json").write_text(json.dumps({**manifest, "keep-away": {**manifest["keep-away"],
                                                                                   "file": file}}))
        with pytest.raises(ConfigSetError, match="must be a plain file name"):
            load_set(data, "keep-away")
