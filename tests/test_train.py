"""sculpt train: checkpoints that load safely, resume, and blend zero-shot."""

import json
import sys
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from sculpt_cli.cli import app
from sculpt_cli.config import FitConfig
from sculpt_cli.errors import InputError, UsageError
from sculpt_cli.model.checkpoint import FORMAT_VERSION, load_checkpoint, save_checkpoint
from sculpt_cli.pipeline.train import TrainConfig, train

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


class Evil:
    """Any class: a checkpoint holding one must not be unpickled."""


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    sys.path.insert(0, str(ROOT / "examples"))
    from collection import make_collection

    d = tmp_path_factory.mktemp("coll")
    make_collection(d, 8, seed=3)
    return d


@pytest.fixture(scope="module")
def trained(collection, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "tiny.pt"
    cfg = TrainConfig(fit=FitConfig(steps=4, iterations=20, hidden=32, code_dim=32, coverage_facing=0.0),
                      pairs_per_iteration=2, val_every=10, checkpoint_every=10, val_pairs=2, val_fraction=0.25)
    summary = train(collection, out, cfg)
    return out, summary


def test_checkpoint_holds_what_the_card_needs(trained):
    out, summary = trained
    ck = load_checkpoint(out)
    assert ck["format_version"] == FORMAT_VERSION and ck["sculpt_version"]
    assert ck["config"]["fit"]["steps"] == 4
    assert ck["iteration"] == 20
    assert len(ck["data"]["sha256"]) == 8 and ck["data"]["val"]  # held-out shapes exist
    assert set(ck["data"]["train"]).isdisjoint(ck["data"]["val"])
    assert ck["validation"]["zero_shot_chamfer"] == pytest.approx(summary["zero_shot_chamfer"])
    assert 0 < summary["zero_shot_chamfer"] < 0.5
    assert out.with_suffix(".png").stat().st_size > 1000
    torch.load(out, weights_only=True)  # plain data and tensors only


def test_resume_continues_from_the_checkpoint(trained, tmp_path):
    out, _ = trained
    copy = tmp_path / "copy.pt"
    copy.write_bytes(out.read_bytes())
    ck = load_checkpoint(copy)
    cfg = TrainConfig.from_dict(ck["config"])
    cfg.fit.iterations = 30
    ck["config"] = __import__("dataclasses").asdict(cfg)
    save_checkpoint(copy, {k: v for k, v in ck.items() if k not in ("format", "format_version", "sculpt_version")})
    summary = train(Path(ck["data"]["folder"]), copy, resume=True)
    again = load_checkpoint(copy)
    assert again["iteration"] == 30 and summary["iterations"] == 30
    assert len(again["history"]["loss"]) == 30


def test_training_clips_its_gradient_and_a_resume_starts_from_the_saved_average(collection, tmp_path,
                                                                                 monkeypatch):
    """``grad_clip`` acts in training as in a per-pair fit (at a tenth of the running average it
    scales every step after the first), and a resumed run takes the checkpoint's average,
    not a fresh start."""
    import sculpt_cli.pipeline.train as train_module
    from sculpt_cli.model.optim import RelativeGradClip

    out = tmp_path / "clipped.pt"
    cfg = TrainConfig(fit=FitConfig(steps=2, iterations=6, hidden=16, code_dim=16, coverage_facing=0.0,
                                    grad_clip=0.1),
                      pairs_per_iteration=2, val_every=6, checkpoint_every=6, val_pairs=1, val_fraction=0.25)
    train(collection, out, cfg)
    saved = load_checkpoint(out)["optimizer"]
    assert saved["clipped"] == 5 and saved["clip_average"] > 0
    seen = []

    class Spy(RelativeGradClip):
        def __call__(self, grads):
            seen.append(None if self.average is None else float(self.average))
            super().__call__(grads)

    monkeypatch.setattr(train_module, "RelativeGradClip", Spy)
    ck = load_checkpoint(out)
    ck["config"]["fit"]["iterations"] = 8
    save_checkpoint(out, {k: v for k, v in ck.items() if k not in ("format", "format_version", "sculpt_version")})
    train(collection, out, resume=True)
    assert seen[0] == pytest.approx(saved["clip_average"], rel=1e-6) and len(seen) == 2
    assert load_checkpoint(out)["optimizer"]["clipped"] == 7


def test_load_refuses_what_is_not_a_checkpoint(tmp_path):
    garbage = tmp_path / "g.pt"
    garbage.write_bytes(b"\x00not a torch file")
    with pytest.raises(InputError, match="not a sculpt checkpoint"):
        load_checkpoint(garbage)

    evil = tmp_path / "evil.pt"
    torch.save({"format": "sculpt-checkpoint", "x": Evil()}, evil)
    with pytest.raises(InputError, match="refusing to unpickle"):
        load_checkpoint(evil)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(InputError, match="no 'sculpt-checkpoint' header"):
        load_checkpoint(other)
    old = tmp_path / "old.pt"
    torch.save({"format": "sculpt-checkpoint", "format_version": 0, "config": {}, "model": {}}, old)
    with pytest.raises(InputError, match="retrain"):
        load_checkpoint(old)


def test_zero_shot_and_refined_blend_from_the_cli(trained, tmp_path, sphere_obj, box_obj):
    out, _ = trained
    r = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--model", str(out), "--out",
                            str(tmp_path / "zs"), "--json"])
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    assert len(report["frames"]) == 4  # T comes from the model
    assert report["fit"]["iterations"] == 0
    assert all(f["check"]["printable"] for f in report["frames"])
    r = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--model", str(out), "--refine", "15",
                            "--out", str(tmp_path / "rf"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["fit"]["iterations"] == 15
    r = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--model", str(out), "--steps", "6",
                            "--out", str(tmp_path / "bad")])
    assert r.exit_code == 2 and "T = 4" in r.output


def test_train_cli_refuses_to_overwrite(trained, collection):
    out, _ = trained
    r = runner.invoke(app, ["train", str(collection), "--out", str(out), "--iterations", "2"])
    assert r.exit_code == 3 and "--resume" in r.output


def test_configs_written_before_the_activation_field_load_as_silu():
    from dataclasses import asdict

    from sculpt_cli.pipeline.fit import build_model

    old = asdict(TrainConfig())
    del old["fit"]["activation"]  # as in checkpoints from the first release
    cfg = TrainConfig.from_dict(old).fit
    assert cfg.activation == "silu"
    assert isinstance(build_model(cfg).step_nets[0].act, torch.nn.SiLU)
    assert TrainConfig.from_dict(asdict(TrainConfig())).fit.activation == TrainConfig().fit.activation


def test_resume_with_more_iterations_extends_the_run(trained, tmp_path):
    out, _ = trained
    copy = tmp_path / "more.pt"
    copy.write_bytes(out.read_bytes())
    folder = load_checkpoint(copy)["data"]["folder"]
    # the CLI: --resume keeps the checkpoint's settings, a larger --iterations extends it
    r = runner.invoke(app, ["train", folder, "--out", str(copy), "--resume", "--iterations", "26", "--quiet"])
    assert r.exit_code == 0, r.output
    again = load_checkpoint(copy)
    assert again["iteration"] == 26 and len(again["history"]["loss"]) == 26
    assert again["config"]["fit"]["iterations"] == 26 and again["config"]["fit"]["hidden"] == 32
    # and without --iterations it is already done: nothing more runs
    r = runner.invoke(app, ["train", folder, "--out", str(copy), "--resume", "--quiet"])
    assert r.exit_code == 0 and load_checkpoint(copy)["iteration"] == 26


def test_a_source_conditioned_model_trains_saves_and_blends_zero_shot(collection, tmp_path, sphere_obj, box_obj):
    out = tmp_path / "src.pt"
    cfg = TrainConfig(fit=FitConfig(steps=3, iterations=6, hidden=16, code_dim=8, encode_source=True,
                                    coverage_facing=0.0),
                      pairs_per_iteration=2, val_every=6, checkpoint_every=6, val_pairs=1, val_fraction=0.25)
    summary = train(collection, out, cfg)
    assert 0 < summary["zero_shot_chamfer"] < 0.5
    ck = load_checkpoint(out)
    assert ck["config"]["fit"]["encode_source"] is True
    assert ck["model"]["step_nets.0.code_in.weight"].shape == (16, 16)  # [E(X_b), E(X_a)]
    r = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--model", str(out), "--out",
                            str(tmp_path / "zs"), "--json"])
    assert r.exit_code == 0, r.output
    assert all(f["check"]["printable"] for f in json.loads(r.stdout)["frames"])


def test_checkpoints_from_before_source_conditioning_load_without_it(trained):
    out, _ = trained
    ck = load_checkpoint(out)
    fit = dict(ck["config"]["fit"])
    fit.pop("encode_source", None)
    fit.pop("encoder_points", None)
    old = TrainConfig.from_dict({**ck["config"], "fit": fit}).fit
    assert old.encode_source is False
    assert old.encoder_points == 0  # trained models encode target_points, as they were trained


def test_per_pair_fits_encode_a_small_subset_and_trained_models_the_full_one():
    import numpy as np

    from sculpt_cli.pipeline.fit import ShapeData

    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3))
    f = np.array([[0, 1, 2], [0, 2, 3], [1, 2, 3], [0, 1, 3]])
    per_pair = ShapeData(v, f, FitConfig(), rng, "cpu")
    assert len(per_pair.encode_idx) == FitConfig().encoder_points == 256
    trained = ShapeData(v, f, TrainConfig().fit, rng, "cpu")
    assert len(trained.encode_idx) == TrainConfig().fit.target_points
    tiny = ShapeData(v, f, FitConfig(target_points=32, target_pool=64), rng, "cpu")
    assert len(tiny.encode_idx) == 64  # at most the whole pool


def test_training_refuses_facing_aware_coverage_it_cannot_feed():
    """Facing-aware coverage reads normals only a per-pair fit refreshes: a training config
    asking for it is refused with a message saying what to set, not trained on stale normals."""
    with pytest.raises(UsageError, match="coverage_facing"):
        TrainConfig(fit=FitConfig(steps=2, iterations=5)).validate()
    assert TrainConfig().fit.coverage_facing == 0.0
    TrainConfig().validate()


def test_training_is_reproducible_from_its_seed(collection, tmp_path):
    cfg = lambda seed: TrainConfig(fit=FitConfig(steps=2, iterations=5, hidden=16, code_dim=8, seed=seed,  # noqa: E731
                                                 coverage_facing=0.0),
                                   pairs_per_iteration=2, val_every=5, checkpoint_every=5, val_pairs=1,
                                   val_fraction=0.25)
    models = []
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        train(collection, tmp_path / f"{name}.pt", cfg(seed))
        models.append(load_checkpoint(tmp_path / f"{name}.pt")["model"])
    assert all(torch.equal(models[0][k], models[1][k]) for k in models[0])  # same seed: same weights
    assert not all(torch.equal(models[0][k], models[2][k]) for k in models[0])


def test_train_cli_architecture_flags_reach_the_checkpoint(collection, tmp_path):
    out = tmp_path / "paper.pt"
    r = runner.invoke(app, ["train", str(collection), "--out", str(out), "--iterations", "2", "--steps", "2",
                            "--target-code-only", "--encoder-scale", "1", "--quiet"])
    assert r.exit_code == 0, r.output
    fit = load_checkpoint(out)["config"]["fit"]
    assert fit["encode_source"] is False and fit["encoder_input_scale"] == 1.0
    r = runner.invoke(app, ["train", str(collection), "--out", str(tmp_path / "new.pt"), "--iterations", "2",
                            "--steps", "2", "--quiet"])
    assert r.exit_code == 0, r.output
    fit = load_checkpoint(tmp_path / "new.pt")["config"]["fit"]
    default = TrainConfig().fit
    assert (fit["encode_source"], fit["encoder_input_scale"]) == (default.encode_source, default.encoder_input_scale)
    assert fit["encoder_points"] == default.encoder_points == 0


def test_an_unreadable_file_in_the_collection_is_skipped_and_recorded(collection, tmp_path):
    # one damaged download among the meshes stopped the whole training with its error
    import shutil

    data = tmp_path / "data"
    shutil.copytree(collection, data)
    (data / "broken.stl").write_bytes(b"solid x\n")
    out = tmp_path / "m.pt"
    r = runner.invoke(app, ["train", str(data), "--out", str(out), "--steps", "2", "--iterations", "2",
                            "--pairs", "1", "--quiet"])
    assert r.exit_code == 0, r.output
    assert "skipped:" in r.stderr and "broken.stl" in r.stderr
    state = load_checkpoint(out)
    assert [s["file"] for s in state["data"]["skipped"]] == ["broken.stl"]
    assert "broken.stl" not in state["data"]["files"] and len(state["data"]["files"]) == 8
    for p in list(data.iterdir())[:7]:
        if p.name != "broken.stl":
            p.unlink()
    with pytest.raises(InputError, match=r"needs at least 3 meshes, found \d \(1 more could not be read"):
        train(data, tmp_path / "m2.pt", TrainConfig(fit=FitConfig(steps=2, iterations=2, coverage_facing=0.0)))
