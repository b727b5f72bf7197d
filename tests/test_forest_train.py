"""Training end to end on toy datasets: report, export, eval, mirror check, dask, bad input."""

import json
from pathlib import Path

import numpy as np
import pytest

from depthskel import config as dsconfig
from depthskel.errors import DataError
from forest import cli, evaluate, testdata, train
from forest.classifier import PartClassifier
from forest.config import ForestConfig

TINY = Path(__file__).resolve().parents[1] / "configs" / "forest" / "tiny.toml"


def tiny(**overrides):
    return dsconfig.load(ForestConfig, TINY, overrides)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    return {
        "train": testdata.toy_dataset(root / "train", 24, seed=1),
        "mirror": testdata.toy_dataset(root / "mirror", 24, seed=1, mirror=True),
        "held": testdata.toy_dataset(root / "held", 12, seed=2),
        "root": root,
    }


def test_train_writes_model_report_and_config(toy):
    out = toy["root"] / "models" / "toy.onnx"
    report = train.main(tiny(), [toy["train"]], out, progress=False)
    assert out.is_file() and (out.parent / "toy.config.toml").is_file()
    saved = json.loads((out.parent / "toy.report.json").read_text())
    assert saved["datasets"][0]["fingerprint"] == report["datasets"][0]["fingerprint"]
    assert len(saved["samples_per_part"]["train"]) == 24
    assert saved["samples_per_part"]["train"][0] > 0  # head
    assert saved["samples_per_part"]["train"][1] == 0  # no neck in toy data
    assert saved["images"]["train"] + saved["images"]["heldout"] == 24
    assert saved["heldout_accuracy"]["pixel_accuracy"] > 0.6
    assert saved["peak_memory_mb"]["self"] > 0 and saved["time_s"]["fit"] >= 0
    assert saved["config"]["learner"]["max_depth"] == 8
    view = PartClassifier(out).training_view
    assert 1.5 <= view["distance_m"] <= 4.0 and view["intrinsics"]["width"] == 160


def test_eval_reports_yaw_and_distance_bins(toy, tmp_path):
    out = toy["root"] / "models" / "eval.onnx"
    train.main(tiny(), [toy["train"]], out, progress=False)
    result = evaluate.main(tiny(), out, [toy["held"]], tmp_path / "rep", progress=False)
    assert [b["bin"] for b in result["by_yaw"]] == ["0-30 deg", "30-60 deg", "60-90 deg", "90-180 deg"]
    assert sum(b["images"] for b in result["by_yaw"]) == 12
    assert result["overall"]["pixels"] == sum(b["pixels"] for b in result["by_distance"])
    # every foreground pixel is scored
    from depthskel.dataset import Dataset

    fg = sum(int(((a["labels"] > 0) & (a["labels"] < 255) & (a["depth"] > 0)).sum())
             for _, a in Dataset(toy["held"]).iter_shards())
    assert result["overall"]["pixels"] == fg
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "Accuracy by |yaw|" in md and "| 0-30 deg |" in md
    for name in ("confusion.png", "accuracy_by_yaw.png", "accuracy_by_distance.png", "eval.json"):
        assert (tmp_path / "rep" / name).stat().st_size > 0
    conf = np.asarray(result["confusion"])
    assert conf.shape == (24, 24) and conf.sum() == fg


def test_eval_with_smoothing_reports_the_forest_alone_beside_it(toy, tmp_path):
    out = toy["root"] / "models" / "smooth.onnx"
    train.main(tiny(), [toy["train"]], out, progress=False)
    clf = PartClassifier(out)
    plain = evaluate.evaluate(clf, [toy["held"]], progress=False)
    smooth = evaluate.evaluate(clf, [toy["held"]], progress=False, smooth_radius_m=0.06)
    assert "forest_alone" not in plain and smooth["smoothing"]["radius_m"] == 0.06
    # the forest's own figures are those of the evaluation without smoothing, bin for bin
    assert smooth["forest_alone"]["overall"] == {k: plain["overall"][k] for k in smooth["forest_alone"]["overall"]}
    assert [b["pixel_accuracy"] for b in smooth["forest_alone"]["by_yaw"]] == [
        b["pixel_accuracy"] for b in plain["by_yaw"]]
    assert smooth["overall"]["pixels"] == plain["overall"]["pixels"]
    assert smooth["overall"]["pixel_accuracy"] != plain["overall"]["pixel_accuracy"]
    md = evaluate.markdown(smooth, {k: "x.png" for k in ("yaw", "distance", "parts", "confusion")})
    assert "the forest alone: pixel accuracy" in md


def test_mirrored_labels_score_worse(toy, tmp_path):
    cfg = tiny()
    good = train.main(cfg, [toy["train"]], tmp_path / "good.onnx", progress=False)
    bad = train.main(cfg, [toy["mirror"]], tmp_path / "bad.onnx", progress=False)
    assert good["datasets"][0]["fingerprint"] != bad["datasets"][0]["fingerprint"]
    acc_good = evaluate.evaluate(PartClassifier(tmp_path / "good.onnx"), [toy["held"]], progress=False)
    acc_bad = evaluate.evaluate(PartClassifier(tmp_path / "bad.onnx"), [toy["held"]], progress=False)
    g, b = acc_good["overall"]["pixel_accuracy"], acc_bad["overall"]["pixel_accuracy"]
    assert g > 0.8 and b < g - 0.3


def test_dask_backend_on_a_local_cluster(toy, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        report = train.main(tiny(), [toy["train"]], tmp_path / "dask.onnx", backend="dask",
                            scheduler=cluster.scheduler_address, progress=False)
    assert report["backend"] == "dask"
    local = train.main(tiny(), [toy["train"]], tmp_path / "local.onnx", progress=False)
    # same seeds, same data: the cluster builds the same trees
    assert report["forest"] == local["forest"]
    assert report["heldout_accuracy"]["pixel_accuracy"] == local["heldout_accuracy"]["pixel_accuracy"]


def test_bad_datasets_get_clear_errors(toy, tmp_path):
    cfg = tiny()
    (tmp_path / "nomanifest").mkdir()
    with pytest.raises(DataError, match="nomanifest.*no manifest.json"):
        train.main(cfg, [tmp_path / "nomanifest"], tmp_path / "m.onnx", progress=False)
    empty = testdata.write_dataset(tmp_path / "empty", [])
    with pytest.raises(DataError, match="empty"):
        train.main(cfg, [empty], tmp_path / "m.onnx", progress=False)
    other = testdata.toy_dataset(tmp_path / "big", 2, seed=3, intr=testdata.TINY.scaled(2.0))
    with pytest.raises(DataError, match="different image sizes"):
        train.main(cfg, [toy["train"], other], tmp_path / "m.onnx", progress=False)
    mixed = testdata.write_dataset(
        tmp_path / "mixed",
        [testdata.toy_arrays(testdata.TINY, 2, 1), testdata.toy_arrays(testdata.TINY.scaled(2.0), 2, 2)],
    )
    with pytest.raises(DataError, match="share one image size"):
        train.main(cfg, [mixed], tmp_path / "m.onnx", progress=False)
    blank = testdata.toy_arrays(testdata.TINY, 2, 1)
    blank["labels"][:] = 0
    with pytest.raises(DataError, match="no training pixels"):
        train.main(cfg, [testdata.write_dataset(tmp_path / "blank", [blank])], tmp_path / "m.onnx", progress=False)


def test_cli_train_and_errors(toy, tmp_path, capsys):
    out = tmp_path / "cli.onnx"
    assert cli.main(["train", "--data", str(toy["train"]), "--config", str(TINY), "--out", str(out), "--quiet"]) == 0
    assert "forest train:" in capsys.readouterr().out
    assert cli.main(["eval", "--model", str(out), "--data", str(toy["held"]), "--config", str(TINY),
                     "--out", str(tmp_path / "r"), "--quiet"]) == 0
    assert cli.main(["eval", "--model", str(toy["train"] / "manifest.json"), "--data", str(toy["held"]),
                     "--out", str(tmp_path / "r2")]) == 2
    assert "manifest.json" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[learner]\nmax_depth = 0\n")
    assert cli.main(["train", "--data", str(toy["train"]), "--config", str(bad), "--out", str(out)]) == 2
    assert "learner.max_depth" in capsys.readouterr().err


def test_make_model_end_to_end_and_resume(tmp_path, capsys, monkeypatch):
    import os

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    pytest.importorskip("synth.generate")
    from forest import make_model

    monkeypatch.chdir(TINY.parents[2])  # data.synth_config is relative to the repository
    cfg = tiny(**{"data.train_images": 8, "data.heldout_images": 4, "sampling.holdout_fraction": 0.0})
    out = tmp_path / "models" / "forest.onnx"
    report = make_model.main(cfg, tmp_path / "work", out, progress=False)
    for name in ("forest.onnx", "forest.report.json", "forest.report.md", "forest.eval.json",
                 "forest.accuracy_by_yaw.png", "forest.confusion.png", "frontback.onnx", "frontback.report.json"):
        assert (out.parent / name).is_file(), name
    fb = json.loads((out.parent / "frontback.report.json").read_text())
    assert fb["config"]["images"] == 12 and len(fb["datasets"]) == 3  # WORK/frontback, votes_back, train
    assert report["heldout_eval"]["images"] == 4
    assert [b["bin"] for b in report["heldout_eval"]["by_yaw"]][0] == "0-30 deg"
    assert set(report["make_model_time_s"]) >= {"generate_train", "generate_heldout", "generate_votes_back", "train",
                                                "evaluate", "total"}
    held = json.loads((tmp_path / "work" / "heldout" / "manifest.json").read_text())
    assert held["seed"] == cfg.data.heldout_seed != cfg.data.train_seed
    capsys.readouterr()
    make_model.main(cfg, tmp_path / "work", out, progress=False)
    rerun = capsys.readouterr().out
    assert "training skipped" in rerun and "front/back classifier kept" in rerun
    # another [eval] table re-evaluates the same trees; another learner retrains
    again = make_model.main(tiny(**{"data.train_images": 8, "data.heldout_images": 4, "sampling.holdout_fraction": 0.0,
                                    "eval.smooth_radius_m": 0.0}), tmp_path / "work", out, progress=False)
    assert "training skipped" in capsys.readouterr().out and again["heldout_eval"]["smoothing"] is None
    # another [votes] table relearns the votes of the same trees
    relearnt = make_model.main(tiny(**{"data.train_images": 8, "data.heldout_images": 4,
                                       "sampling.holdout_fraction": 0.0, "votes.pixels_per_image": 50}),
                               tmp_path / "work", out, progress=False)
    assert "training skipped" in capsys.readouterr().out and relearnt["votes"]["pixels_per_image"] == 50
    # the training images rebuilt as the runtime's views are trained on beside them, the head's votes learnt there
    built = make_model.main(tiny(**{"data.train_images": 8, "data.heldout_images": 4, "sampling.holdout_fraction": 0.0,
                                    "data.built_views_images": 8, "votes.built_joints": ["head"]}),
                            tmp_path / "work", tmp_path / "built" / "forest.onnx", progress=False)
    assert len(built["datasets"]) == 2 and built["votes"]["data_joints"] == ["head"]
    assert json.loads((tmp_path / "work" / "train_built" / "manifest.json").read_text())["complete"]
    make_model.main(tiny(**{"data.train_images": 8, "data.heldout_images": 4, "sampling.holdout_fraction": 0.0,
                            "learner.max_depth": 6}), tmp_path / "work", out, progress=False)
    assert "training skipped" not in capsys.readouterr().out


def test_extra_images_posed_from_a_pose_set(tmp_path, monkeypatch):
    """data.extra_pose_set poses every extra training image from that set; a missing set or neither source is
    named in the error."""
    import os

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    pytest.importorskip("synth.generate")
    from depthskel.errors import ConfigError
    from forest import make_model

    monkeypatch.chdir(TINY.parents[2])
    with pytest.raises(ConfigError, match="data.extra_kinds"):
        tiny(**{"data.extra_images": 2})
    with pytest.raises(ConfigError, match="data.extra_pose_set: no/such.npz not found"):
        make_model.main(tiny(**{"data.extra_images": 2, "data.extra_pose_set": "no/such.npz"}), tmp_path / "w",
                        tmp_path / "m" / "forest.onnx", progress=False)
    cfg = tiny(**{"data.extra_images": 3, "data.extra_pose_set": "synth/data/cmu131_poses.npz"})
    times = {}
    [folder] = make_model._extra_sets(cfg, Path(cfg.data.synth_config), tmp_path / "w", times)
    sources = []
    for shard in sorted(folder.glob("shard-*.npz")):
        with np.load(shard) as z:
            sources += [json.loads(str(m))["pose_source"] for m in z["meta_json"]]
    assert len(sources) == 3 and all(s.startswith("mocap:131_") for s in sources), sources
    assert times["generate_extra"] > 0


def test_fused_views_of_a_synthetic_camera_network(tmp_path, monkeypatch):
    """data.fused_views_images renders several views of every pose (WORK/train_network) and fuses random subsets
    of them (WORK/train_fused) with the number of cameras asked for; bad camera ranges and a fused vote source
    without fused views are named in the error."""
    import os

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    pytest.importorskip("synth.generate")
    from depthskel.dataset import Dataset
    from depthskel.errors import ConfigError
    from forest import make_model

    monkeypatch.chdir(TINY.parents[2])
    with pytest.raises(ConfigError, match="data.fused_views_cameras"):
        tiny(**{"data.fused_views_cameras": [3, 2]})
    with pytest.raises(ConfigError, match="votes.built_source"):
        tiny(**{"votes.built_source": "fused", "votes.built_joints": ["neck"]})
    cfg = tiny(**{"data.fused_views_images": 8, "data.fused_views_cameras": [2, 2], "data.fused_views_per_pose": 2})
    times = {}
    [fused] = make_model._fused_sets(cfg, Path(cfg.data.synth_config), tmp_path / "w", times, progress=False)
    network = Dataset(tmp_path / "w" / "train_network")
    assert network.n_images == 8 and network.manifest["config"]["bodies"]["views_per_pose"] == 2
    metas = []
    for shard in Dataset(fused).shards:
        with np.load(shard) as z:
            metas += [json.loads(str(m))["built_view"] for m in z["meta_json"]]
            assert (z["labels"] > 0).any()
    # 4 poses of 2 views, 2 fused views each; a pose whose two cameras both see the back gives none
    assert 1 <= len(metas) <= 8 and all(m["cameras"] == 2 for m in metas)
    assert all(len(set(m["source_images"])) == 2 for m in metas)
    assert times["generate_network"] > 0 and "build_fused_views" in times
