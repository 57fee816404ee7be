"""NDF weights on disk: the shipped files load as plain tensors; a wrong or foreign file says what is wrong."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from nodtamp.errors import NodTampError, UnknownNameError
from nodtamp.ndf import NDFConfig, NDFModel
from nodtamp.ndf.training import TrainConfig
from nodtamp.ndf.weights import (
    WEIGHTS_DIR,
    available_categories,
    export_weights,
    load_checkpoint,
    load_model,
    read_weights,
)


def _small() -> NDFModel:
    torch.manual_seed(0)
    return NDFModel(NDFConfig(latent_channels=8, encoder_channels=8, edge_channels=4, hidden=16)).eval()


def test_every_shipped_file_loads_with_weights_only():
    cats = available_categories()
    assert {"mug", "cabinet", "stand"} <= set(cats)
    for cat in cats:
        blob = torch.load(WEIGHTS_DIR / f"{cat}.pt", weights_only=True)
        model = load_model(cat)
        assert not model.training and not any(p.requires_grad for p in model.parameters())
        for name, value in model.state_dict().items():  # the stored values, unchanged
            assert torch.equal(value, blob["state_dict"][name]), (cat, name)
    assert load_model("mug") is load_model("mug")  # cached per process


def test_a_file_of_another_category_names_the_file_the_category_and_the_expectation(tmp_path):
    shutil.copy(WEIGHTS_DIR / "mug.pt", tmp_path / "cabinet.pt")
    shutil.copy(WEIGHTS_DIR / "mug.json", tmp_path / "cabinet.json")  # its provenance says "mug"
    with pytest.raises(NodTampError, match=r"cabinet\.pt.*'cabinet'.*trained for category 'mug'.*expected"):
        load_model("cabinet", tmp_path)
    # A file that records its own category is judged by it.
    model = _small()
    torch.save({"category": "bowl", "config": model.cfg.to_dict(), "state_dict": model.state_dict()},
               tmp_path / "mug.pt")
    with pytest.raises(NodTampError, match=r"mug\.pt.*'mug'.*'bowl'"):
        load_model("mug", tmp_path)


def test_an_older_config_or_state_dict_is_a_clear_error(tmp_path):
    model = _small()
    config = {**model.cfg.to_dict(), "n_heads": 2}  # a field this NDFConfig does not have
    torch.save({"config": config, "state_dict": model.state_dict()}, tmp_path / "mug.pt")
    with pytest.raises(NodTampError, match=r"mug\.pt.*'mug'.*n_heads.*NDFConfig fields"):
        read_weights(tmp_path / "mug.pt", "mug")
    state = {k: v for k, v in model.state_dict().items() if not k.startswith("decoder.frame_dirs")}
    torch.save({"config": model.cfg.to_dict(), "state_dict": state}, tmp_path / "mug.pt")
    with pytest.raises(NodTampError, match=r"mug\.pt.*'mug'.*do not fit this architecture.*frame_dirs"):
        read_weights(tmp_path / "mug.pt", "mug")
    torch.save({"state_dict": model.state_dict()}, tmp_path / "mug.pt")
    with pytest.raises(NodTampError, match=r"mug\.pt.*'config' and 'state_dict'"):
        read_weights(tmp_path / "mug.pt", "mug")


class _NotATensor:
    pass


def test_a_file_holding_other_objects_is_refused_without_running_it(tmp_path):
    torch.save({"config": {}, "state_dict": {}, "extra": _NotATensor()}, tmp_path / "mug.pt")
    with pytest.raises(NodTampError, match=r"mug\.pt.*cannot load as plain tensors"):
        read_weights(tmp_path / "mug.pt", "mug")
    (tmp_path / "bin.pt").write_bytes(b"not a torch file")
    with pytest.raises(NodTampError, match=r"bin\.pt.*'bin'"):
        read_weights(tmp_path / "bin.pt", "bin")
    with pytest.raises(UnknownNameError, match="teapot.*valid choices.*bin"):
        load_model("teapot", tmp_path)


def test_export_writes_a_file_that_loads_back(tmp_path, small_model):
    cfg = TrainConfig(category="bowl", steps=1, model=small_model.cfg)
    torch.save({"step": 1, "elapsed_s": 0.5}, tmp_path / "checkpoint.pt")
    path = export_weights(small_model, cfg, tmp_path, out_dir=tmp_path / "w")
    meta = json.loads((tmp_path / "w" / "bowl.json").read_text())
    assert meta["category"] == "bowl" and meta["steps"] == 1 and meta["train_config"]["scale_jitter"] == [0.85, 1.15]
    loaded = read_weights(path, "bowl")
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(), small_model.state_dict().values(),
                                                   strict=True))


def test_checkpoints_with_a_numpy_learning_rate_still_load(tmp_path):
    torch.save({"optimizer": {"param_groups": [{"lr": np.float64(1e-3)}]}, "step": 3}, tmp_path / "checkpoint.pt")
    ckpt = load_checkpoint(tmp_path / "checkpoint.pt")
    assert ckpt["step"] == 3 and float(ckpt["optimizer"]["param_groups"][0]["lr"]) == 1e-3


def test_folder_provider_takes_its_own_files_and_falls_back_to_the_shipped_ones(tmp_path):
    from nodtamp.ndf.weights import WEIGHTS_DIR, folder_provider, load_model

    with pytest.raises(NodTampError, match="weight files"):
        folder_provider(tmp_path)
    shutil.copy(WEIGHTS_DIR / "mug.pt", tmp_path / "mug.pt")
    provide = folder_provider(tmp_path)
    own, shipped = provide("mug"), load_model("mug")
    assert own is not shipped  # loaded from the folder, its own cache entry
    assert provide("bin") is load_model("bin")  # not in the folder: the shipped file


def test_the_provenance_command_remakes_the_run():
    from nodtamp.ndf.training import TrainConfig
    from nodtamp.ndf.weights import _command

    assert _command(TrainConfig(category="mug", steps=3000)) == "nodtamp train-ndf --category mug --steps 3000"
    tuned = TrainConfig(category="mug", steps=2000, init_from="w/mug.pt", consistency_weight=0.1, lr=3e-4)
    assert _command(tuned) == ("nodtamp train-ndf --category mug --steps 2000 --init-from w/mug.pt "
                               "--consistency 0.1 --lr 0.0003")
    settled = TrainConfig(category="mug", steps=10, model=NDFConfig(frame_fit="spin"))
    assert _command(settled) == "nodtamp train-ndf --category mug --steps 10 --frame-fit spin"
    wider = TrainConfig(category="mug", steps=10, train_instances=96)
    assert _command(wider) == "nodtamp train-ndf --category mug --steps 10 --instances 96"
