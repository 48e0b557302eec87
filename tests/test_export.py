"""Exported players (pebs.export): every registered algorithm plays the same actions from its
export as from its run dir, bit for bit; what a player file holds; broken files refused."""

import json
from pathlib import Path

import pytest
import torch

from pebs.baselines.learned import LearnedPlayer
from pebs.checkpoints import PLAYER_FILE, read_player
from pebs.envs.pursuit_evasion import make_env
from pebs.evaluation import play_episodes
from pebs.export import export_run
from pebs.losses.base import ALGORITHMS
from pebs.players import add_player_transforms
from pebs.training import run_training

pytestmark = pytest.mark.slow  # every test needs a training (the two module fixtures), some an app in a subprocess


@pytest.fixture(scope="module")
def saved_run(smoke_config):
    """``saved_run(run_dir, *overrides)``: ``run_dir`` once a quiet smoke run of ``overrides``
    has trained there one epoch and checkpointed (small networks)."""

    def saved_run(run_dir: Path, *overrides) -> Path:
        run_training(
            smoke_config("train.epochs=1", "train.min_buffer=64", "train.updates_per_epoch=2", *overrides, quiet=True),
            run_dir,
        )
        return run_dir

    return saved_run


class Recorded:
    """A player that also keeps every action it wrote."""

    def __init__(self, player, agent):
        self.player, self.agent, self.actions = player, agent, []

    def __call__(self, td):
        td = self.player(td)
        self.actions.append(td.get((self.agent, "action")).clone())
        return td


def actions_of(checkpoint: Path, episodes: int = 4) -> list[list[torch.Tensor]]:
    """Both sides' actions, every move, of ``checkpoint``'s players against each other."""
    env = make_env(
        batch_size=2, pool_size=2, resolution=64, n_reflex=5, max_steps=20, split="test", polygon_order="sequential"
    )
    players = [
        Recorded(
            LearnedPlayer(agent, env.base_env.bank, env.base_env.config, seed=3, checkpoint=str(checkpoint)), agent
        )
        for agent in ("pursuer", "evader")
    ]
    add_player_transforms(env, *(p.player for p in players))
    play_episodes(env, *players, episodes=episodes, seed=7, progress=False)
    return [p.actions for p in players]


@pytest.fixture(scope="module", params=sorted(ALGORITHMS))
def run_and_export(request, tmp_path_factory, saved_run):
    root = tmp_path_factory.mktemp(request.param)
    run = saved_run(root / "run", f"algo={request.param}")
    return request.param, run, export_run(run, root / "player")


def test_an_export_plays_the_same_actions_as_its_run_dir(run_and_export):
    _, run, player = run_and_export
    from_run, from_export = actions_of(run), actions_of(player)
    for side_run, side_export in zip(from_run, from_export):
        assert len(side_run) == len(side_export) > 0
        for a, b in zip(side_run, side_export):
            assert torch.equal(a, b)


def test_an_export_holds_only_what_acts_and_describes_itself(run_and_export):
    algorithm, run, player = run_and_export
    meta = read_player(player)
    assert {p["algo"]["name"] for p in meta["players"].values()} == {algorithm}
    assert meta["train_seed"] == 0 and meta["epoch"] == 1 and meta["env"]["resolution"] == 64
    assert meta["play_steering"] == "straight" and meta["commit"] and meta["exported_commit"]
    from safetensors.torch import load_file

    for entry in meta["weights"].values():
        keys = load_file(str(player / entry["file"])).keys()
        assert keys and not any("qvalue" in k or "critic" in k or "target" in k for k in keys), sorted(keys)
    assert not list(player.parent.glob(".player.*"))  # no staging directory left behind


def test_a_pursuer_only_copy_keeps_the_pursuers_networks_and_names_what_it_lacks(run_and_export, tmp_path):
    """What a results folder keeps of a player whose evader no table plays (two-step PEBS)."""
    from pebs.checkpoints import copy_player, read_weights

    _, _, player = run_and_export
    meta = read_player(player)
    copy = copy_player(player, tmp_path / "pursuer_only", ["pursuer"])
    kept = read_player(copy)
    assert list(kept["players"]) == ["pursuer"] and kept["agents"] == ["pursuer"]
    learner = meta["players"]["pursuer"]["learner"]
    assert list(kept["weights"]) == [learner]
    assert {k: v for k, v in kept.items() if k not in ("players", "agents", "weights")} == {
        k: v for k, v in meta.items() if k not in ("players", "agents", "weights")
    }
    source, copied = read_weights(player, learner), read_weights(copy, learner)
    assert source.keys() == copied.keys() and all(torch.equal(copied[k], v) for k, v in source.items())
    env = make_env(batch_size=2, pool_size=2, resolution=64, n_reflex=5, max_steps=20, split="test")
    with pytest.raises(ValueError, match=r"holds no evader \(it has \['pursuer'\]\)"):
        LearnedPlayer("evader", env.base_env.bank, env.base_env.config, seed=3, checkpoint=str(copy))
    with pytest.raises(ValueError, match="keep some of the sides it has"):
        copy_player(copy, tmp_path / "again", ["evader"])


@pytest.fixture(scope="module")
def pebs_export(tmp_path_factory, saved_run):
    root = tmp_path_factory.mktemp("pebs")
    return export_run(saved_run(root / "run"), root / "player")


def broken_copy(player: Path, tmp_path: Path) -> Path:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(player, copy)
    return copy


def damaged(pebs_export: Path, tmp_path: Path, damage: str) -> Path:
    player = broken_copy(pebs_export, tmp_path)
    if damage == "missing":
        (player / "pursuer.safetensors").unlink()
    elif damage == "altered":
        data = bytearray((player / "pursuer.safetensors").read_bytes())
        data[-1] ^= 1
        (player / "pursuer.safetensors").write_bytes(bytes(data))
    elif damage == "algorithm":
        meta = json.loads((player / PLAYER_FILE).read_text())
        meta["players"]["pursuer"]["algo"]["name"] = "sac_nope"
        (player / PLAYER_FILE).write_text(json.dumps(meta))
    return player


@pytest.mark.parametrize(
    "damage, resolution, message",
    [
        ("missing", 64, "its weight file pursuer.safetensors is missing; export it again (pebs-export RUN --out {p})."),
        (
            "altered",
            64,
            "pursuer.safetensors does not match the sha256 in player.json (altered or partly copied); "
            "export it again (pebs-export RUN --out {p}).",
        ),
        ("algorithm", 64, "names algorithm 'sac_nope' for the pursuer, which is not registered"),
        (None, 128, "checkpoint '{p}' was trained at resolution 64 but env.resolution=128; set env.resolution=64."),
    ],
)
def test_a_broken_export_is_one_sentence(pebs_export, tmp_path, damage, resolution, message):
    player = damaged(pebs_export, tmp_path, damage)
    env = make_env(batch_size=2, pool_size=2, resolution=resolution, n_reflex=5)
    with pytest.raises(ValueError) as error:
        LearnedPlayer("pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(player))
    assert message.format(p=player) in str(error.value) and "\n" not in str(error.value)


def test_a_broken_export_on_the_command_line_exits_with_one_line(pebs_export, tmp_path, run_cli):
    player = damaged(pebs_export, tmp_path, "altered")
    out = run_cli(
        "pebs-eval",
        "pursuer=learned",
        f"pursuer.checkpoint={player}",
        "evader=rash",
        "eval.episodes=2",
        "env.batch_size=2",
        "env.max_steps=10",
        "eval.progress=false",
        f"hydra.run.dir={tmp_path}",
        cwd=tmp_path,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr[-2000:]
    assert out.stderr.strip() == (
        f"error: exported player '{player}': pursuer.safetensors does not match the "
        f"sha256 in player.json (altered or partly copied); export it again (pebs-export "
        f"RUN --out {player})."
    )


def test_a_half_written_export_is_never_a_player(pebs_export, tmp_path):
    """A killed export leaves only its hidden staging directory, which is no player."""
    staging = tmp_path / ".player.x.tmp"
    broken_copy(pebs_export, tmp_path).rename(staging)
    (staging / PLAYER_FILE).unlink()  # killed before its player.json was written
    env = make_env(batch_size=2, pool_size=2, resolution=64, n_reflex=5)
    for path, message in ((tmp_path / "player", "does not exist"), (staging, "holds no pebs-train checkpoint")):
        with pytest.raises((ValueError, FileNotFoundError), match=message):
            LearnedPlayer("pursuer", env.base_env.bank, env.base_env.config, checkpoint=str(path))


def test_pebs_export_cli_writes_a_player_and_refuses_to_export_one(pebs_export, tmp_path, run_cli):
    run = pebs_export.parent / "run"
    out = run_cli("pebs-export", str(run), "--out", str(tmp_path / "p"))
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"wrote {tmp_path / 'p'} (evader sac_pebs, pursuer sac_pebs; epoch 1")
    again = run_cli("pebs-export", str(tmp_path / "p"))
    assert again.returncode == 2 and "is already an exported player" in again.stderr


def test_an_export_is_a_frozen_opponent_but_never_a_warm_start(pebs_export, tmp_path):
    """It holds no critics: a learner that trains on refuses it, a frozen one acts with it."""
    from pebs.checkpoints import learner_from_checkpoint, load_learner_state
    from pebs.losses.base import EnvInfo, make_learner

    meta = read_player(pebs_export)
    learner = make_learner(meta["players"]["pursuer"]["algo"], ("pursuer",), EnvInfo.from_saved(meta["env"]))
    with pytest.raises(ValueError, match="holds only what acts, so it can play or be a frozen opponent"):
        load_learner_state(learner, pebs_export, "pursuer")
    load_learner_state(learner, pebs_export, "pursuer", frozen=True)
    played, _ = learner_from_checkpoint(pebs_export.parent / "run", "pursuer", acting_only=True)
    for key, tensor in played.acting_state_dict().items():
        assert torch.equal(learner.state_dict()[key], tensor), key


def test_an_export_never_replaces_a_folder_that_is_no_player(pebs_export, tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="exists and is not an exported player"):
        export_run(pebs_export.parent / "run", tmp_path)
    assert (tmp_path / "keep.txt").read_text() == "mine"
