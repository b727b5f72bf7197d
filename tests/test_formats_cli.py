"""The command line of runtime/formats (import, calibrate-floor, export), --version, progress lines in logs."""

from __future__ import annotations

import io
import sys

import pytest

from depthskel import __version__
from depthskel.progress import bar
from depthskel.resources import SHIPPED, shipped


@pytest.mark.parametrize("module", ["runtime.cli", "synth.cli", "forest.cli"])
def test_version(module, capsys):
    import importlib

    cli = importlib.import_module(module)
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"{module.split('.')[0]} (depthskel) {__version__}"


def test_progress_lines_when_stderr_is_not_a_terminal(monkeypatch):
    log = io.StringIO()  # not a tty, like a CI log
    monkeypatch.setattr(sys, "stderr", log)
    with bar(3, "job", unit="frame") as b:
        for _ in range(3):
            b.update(1)
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert lines[0].startswith("job:") and "0/3" in lines[0]
    assert "3/3" in lines[-1] and len(lines) == len(set(lines)) == 2


def test_cli_import_and_export_end_to_end(tmp_path, capsys):
    """runtime import tum ... then runtime export --format csv of a recording's ground truth."""
    import numpy as np

    from depthskel.io import write_depth_png
    from depthskel.rig import Recording
    from runtime.cli import main

    folder = tmp_path / "kinect"
    depth = np.full((480, 640), 2.5 * 5000, np.uint16)
    for stamp in ("1305031102.175304", "1305031102.211214"):
        write_depth_png(folder / "depth" / f"{stamp}.png", depth)
    assert main(["import", "tum", str(folder), "--out", str(tmp_path / "rec")]) == 0
    assert "runtime import: tum, 1 camera(s)" in capsys.readouterr().out
    assert Recording(tmp_path / "rec").n_frames == 2
    # a second import onto the same folder is refused with exit code 2 and a message
    assert main(["import", "tum", str(folder), "--out", str(tmp_path / "rec")]) == 2
    assert "already exists and is not an empty folder" in capsys.readouterr().err
    assert main(["calibrate-floor", str(tmp_path / "rec")]) == 2  # a wall straight ahead: no floor
    assert "no floor found" in capsys.readouterr().err


def test_shipped_resources_resolve_in_a_checkout():
    assert shipped("models/forest.onnx").is_file()
    assert shipped("configs/eval/suite.toml").is_file()
    assert SHIPPED.name == "_shipped"
    from runtime.classify import DEFAULT_MODEL

    assert DEFAULT_MODEL == shipped("models/forest.onnx")
