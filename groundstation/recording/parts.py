"""Which files make one recording: the parts of a split recording (:mod:`.split`) belong
together, in the order of their ``split`` metadata's ``index``; any other file stands
alone. A folder stands for the MCAP files in it."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from groundstation.recording.reading import RecordingReadError, open_recording
from groundstation.recording.split import SPLIT_METADATA


def expand_folders(paths: Sequence[Path]) -> list[Path]:
    """Each folder replaced by its ``*.mcap`` files (sorted by name)."""
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            if not found:
                raise RecordingReadError(path, "is a folder with no .mcap file in it")
            files.extend(found)
        else:
            files.append(path)
    return files


def group_parts(paths: Sequence[Path]) -> list[list[Path]]:
    """The recordings among ``paths`` (folders expanded), each as its files in order; the
    recordings in the order of their first file."""
    groups: dict[tuple[Path, str], list[tuple[int, Path]]] = {}
    order: list[tuple[Path, str]] = []
    for path in expand_folders(paths):
        split = open_recording(path).metadata.get(SPLIT_METADATA)
        if split is None or not split.get("index", "").isdigit():
            key, index = (path, ""), 0
        else:
            key, index = (path.parent, split.get("base", "")), int(split["index"])
        if key not in groups:
            groups[key] = []
            order.append(key)
        groups[key].append((index, path))
    return [[p for _i, p in sorted(groups[k])] for k in order]
