"""Every checked-in config file loads and validates with its stage's dataclass."""

from __future__ import annotations

from pathlib import Path

import pytest

from depthskel import config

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


def test_runtime_default_file_is_the_defaults():
    from runtime.config import RuntimeConfig

    assert config.load(RuntimeConfig, ROOT / "configs" / "runtime" / "default.toml") == RuntimeConfig()
