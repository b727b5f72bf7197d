"""Every checked-in config file loads and validates with its stage's dataclass."""

from __future__ import annotations

from pathlib import Path

import pytest

from depthskel import config

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def _classes():
    from forest.config import ForestConfig
    from runtime.config import RuntimeConfig
    from runtime.evaluation.evaluate import SuiteConfig
    from synth.generate import SynthConfig
    from synth.record import RecordConfig

    return {
        "synth": SynthConfig,
        "forest": ForestConfig,
        "runtime": RuntimeConfig,
        "record": RecordConfig,
        "eval": SuiteConfig,
    }


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*/*.toml")), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_config_file_loads(path):
    cls = _classes()[path.parent.name]
    cfg = config.load(cls, path)
    # The resolved config written beside outputs reads back to the same values.
    assert config.from_dict(cls, config.to_dict(cfg)) == cfg
    # Every value written in the file is the one the stage gets (nothing dropped or
    # replaced by a default); every other field keeps its default.
    written = config.flatten(tomllib.loads(path.read_text()))
    loaded = config.flatten(config.to_dict(cfg))
    defaults = config.flatten(config.to_dict(cls()))
    assert set(written) <= set(loaded)
    for key, value in loaded.items():
        want = written.get(key, defaults[key])
        assert value == want or (isinstance(value, float) and value == pytest.approx(want)), (key, value, want)


def test_tiny_configs_say_what_the_tests_rely_on():
    """The values the fast tests are sized for, read through the loaders (hand-checked against the files)."""
    from runtime.evaluation.evaluate import SuiteConfig
    from synth.generate import SynthConfig
    from synth.record import RecordConfig

    synth = config.load(SynthConfig, ROOT / "configs" / "synth" / "tiny.toml")
    assert (synth.camera.width, synth.camera.height, synth.camera.fx, synth.camera.cx) == (160, 120, 131.25, 79.5)
    assert synth.output.shard_size == 4 and synth.bodies.images_per_body == 4
    rec = config.load(RecordConfig, ROOT / "configs" / "record" / "tiny.toml")
    assert (rec.seed, rec.frames, rec.fps, rec.cameras.count, rec.cameras.image_scale) == (5900000, 4, 15.0, 2, 0.25)
    suite = config.load(SuiteConfig, ROOT / "configs" / "eval" / "suite.toml")
    assert suite != SuiteConfig()  # the suite file is not just the defaults


def test_runtime_default_file_is_the_defaults():
    from runtime.config import RuntimeConfig

    assert config.load(RuntimeConfig, ROOT / "configs" / "runtime" / "default.toml") == RuntimeConfig()
