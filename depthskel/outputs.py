"""Output folders owned by the command that writes them: staged, then swapped in whole.

A command writes its outputs into a hidden staging folder inside ``--out``
(``.<command>.partial/``); when the run ends (completed, or stopped by
SIGINT / SIGTERM with valid files of the frames done) :meth:`OutputFolder.commit`
removes the command's earlier outputs, moves the new ones in and records
their names in ``.outputs.json``. So a re-run never leaves a mix of old and
new files (a 10-frame ``video.mp4`` beside 3-frame skeletons), a failed or
killed run leaves the earlier outputs as they were (the staging folder is
removed, or cleared by the next run), and files the command did not write
are never touched. A folder holding another command's outputs is refused:
their files would mix.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from depthskel.errors import ConfigError, DataError, bad_value
from depthskel.io import atomic_write_json, check_writable_dir
from depthskel.validate import parse_json, read_text

MANIFEST = ".outputs.json"
"""File naming the command that wrote a folder's outputs and the outputs' names."""


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def check_out_folder(out: str | os.PathLike, *inputs: str | os.PathLike) -> None:
    """ConfigError if the output folder is one of the input folders (its files would be replaced)."""
    target = Path(out).resolve()
    for folder in inputs:
        if Path(folder).resolve() == target:
            raise ConfigError(bad_value("command line", "out", str(out), f"a folder other than the input {folder}"))


class OutputFolder:
    """The outputs of one command in one folder.

    Parameters
    ----------
    folder : path
        The ``--out`` folder (created if needed; must be writable).
    command : str
        The command, e.g. ``"runtime track"``.
    owned : sequence of str
        Names the command always writes or may write (``video.mp4``): earlier
        files of these names are its own even without a manifest (outputs of
        versions that wrote none).

    Raises
    ------
    DataError
        The folder is not writable, or holds another command's outputs.
    """

    def __init__(self, folder: str | os.PathLike, command: str, owned=()):
        self.folder = check_writable_dir(folder)
        self.command = command
        self.owned = set(owned)
        old = self._manifest()
        if old is not None and old["command"] != command:
            raise DataError(
                f"{self.folder}: holds the outputs of '{old['command']}' ({', '.join(old['files']) or 'none'}); "
                f"'{command}' does not mix its outputs with another command's: choose another output folder")
        self.old_files = set(old["files"]) if old is not None else set()
        self.stage = self.folder / f".{command.replace(' ', '-')}.partial"
        _remove(self.stage)  # what a killed run left
        self.stage.mkdir()

    def _manifest(self) -> dict | None:
        path = self.folder / MANIFEST
        if not path.is_file():
            return None
        try:
            obj = parse_json(read_text(path, "an outputs manifest"), str(path))
        except DataError:
            obj = None
        if not (isinstance(obj, dict) and isinstance(obj.get("command"), str) and isinstance(obj.get("files"), list)
                and all(isinstance(f, str) and f and "/" not in f and f not in (".", "..") for f in obj["files"])):
            raise DataError(f"{path}: not an outputs manifest of this project (expected "
                            '{"command": ..., "files": [names]}); remove it or choose another output folder')
        return obj

    def path(self, name: str) -> Path:
        """Where to write output ``name`` during the run (inside the staging folder)."""
        return self.stage / name

    def commit(self, keep=()) -> list[str]:
        """Replace the command's earlier outputs by the staged ones.

        Parameters
        ----------
        keep : sequence of str
            Outputs already in place in the folder that are part of this run
            (the suite's per-recording folders, committed by their own run).

        Returns
        -------
        list of str, the names of this run's outputs
        """
        new = sorted(p.name for p in self.stage.iterdir())
        keep = sorted(set(keep) - set(new))
        for name in sorted((self.old_files | self.owned | set(new)) - set(keep)):
            _remove(self.folder / name)
        for name in new:
            os.replace(self.stage / name, self.folder / name)
        _remove(self.stage)
        files = sorted(new + keep)
        atomic_write_json(self.folder / MANIFEST, {"command": self.command, "files": files})
        return files

    def abort(self) -> None:
        """Drop the staged outputs; the earlier ones stay as they were."""
        _remove(self.stage)
