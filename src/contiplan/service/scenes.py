"""Scenes kept by the service, and the files a request's scenario names.

The service opens no file a request names. Mesh and cloud data travel in the request
(``files``: name -> base64 content); the service writes them into its own folder, named by
their content, and an obstacle's ``file`` must be one of those names. Only a service started
with ``--data-dir DIR`` also reads files inside DIR that a request names (relative names,
never leaving DIR). A built-in scenario named by a request reads its own packaged files.

``POST /v1/scenes`` keeps a scenario and its files under an id (a hash of both, so the same
upload gives the same id); requests then name the scene instead of sending it again, and the
workers keep what is dear to build from it (grids, packed models) between requests. The
store keeps the ``max_scenes`` most recently used scenes.
"""

from __future__ import annotations

import base64
import binascii
import copy
import functools
import hashlib
import json
import re
import shutil
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from contiplan.errors import ContiplanError, InputError
from contiplan.io.scenario_files import builtin_names, load_scenario, scenario_to_dict
from contiplan.service.bodies import Target
from contiplan.service.config import Limits

#: A file name a request may give: letters, digits, '.', '_', '-'; not starting with '.'.
FILE_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,127}")


class SceneNotFound(ContiplanError, LookupError):
    """No scene has this id (answered 404)."""

    def __init__(self, scene: str) -> None:
        self.scene = scene
        super().__init__(
            f"scene = {scene[:80]!r}: no such scene (upload it with POST /v1/scenes; "
            "the service keeps the most recently used ones)"
        )


@dataclass(frozen=True)
class Resolved:
    """A request's scenario, ready for a worker.

    Attributes:
        document: the scenario document, each obstacle's ``file`` an absolute path the
            service chose.
        names: absolute path -> the name the request gave (to answer in its terms).
        key: what the time a request takes depends on (the scene and its files, not the
            start, goal or seed): the scheduler learns per key.
        scene: the stored scene's id, or None.
    """

    document: dict[str, Any]
    names: dict[str, str] = field(default_factory=dict)
    key: str = ""
    scene: str | None = None


@dataclass(frozen=True)
class _Stored:
    document: dict[str, Any]
    files: dict[str, Path]
    builtin: bool


class SceneStore:
    """Scenes and request files in ``root`` (a folder of the service's own).

    Args:
        root: where files are written (one folder per content hash).
        data_dir: a folder requests may name files in, or None.
        limits: request limits (files per request, scenes kept, scenario sizes).
    """

    def __init__(self, root: Path, data_dir: Path | None, limits: Limits) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.data_dir = None if data_dir is None else Path(data_dir).resolve()
        self.limits = limits
        self._scenes: OrderedDict[str, _Stored] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._scenes)

    def put(self, scenario: Any, files: dict[str, str] | None) -> str:
        """Keep a scenario (document or built-in name) and its files; its id."""
        stored = self._stored(scenario, files)
        ident = _digest(
            {
                "document": stored.document,
                "files": {k: _file_digest(p) for k, p in stored.files.items()},
            }
        )
        with self._lock:
            self._scenes[ident] = stored
            self._scenes.move_to_end(ident)
            while len(self._scenes) > self.limits.max_scenes:
                self._scenes.popitem(last=False)
        return ident

    def forget(self, ident: str) -> None:
        """Drop a scene (one whose preparation failed)."""
        with self._lock:
            self._scenes.pop(ident, None)

    def resolve(self, target: Target) -> Resolved:
        """The scenario a request is about, its start and goal replaced by the request's,
        its files resolved.

        Raises:
            InputError: neither or both of scenario and scene; a bad file name, a file the
                request did not send; a scenario over the limits.
            SceneNotFound: no scene with that id.
        """
        if (target.scenario is None) == (target.scene is None):
            raise InputError(
                "scenario",
                None,
                "give either 'scenario' (a scenario, or a "
                "built-in scenario's name) or 'scene' (an id from /v1/scenes)",
            )
        if target.scene is not None:
            if target.files is not None:
                raise InputError(
                    "files", "<files>", "belong to the scene: send them with POST /v1/scenes"
                )
            stored = self._get(target.scene)
            key = target.scene
        else:
            stored = self._stored(target.scenario, target.files)
            key = _digest({"document": stored.document, "files": sorted(stored.files)})
        document = copy.deepcopy(stored.document)
        if target.start is not None:
            document["start"] = target.start
        if target.goal is not None:
            document["goal"] = target.goal
        names: dict[str, str] = {}
        if not stored.builtin:
            obstacles = document.get("obstacles")
            for i, table in enumerate(obstacles if isinstance(obstacles, list) else []):
                if isinstance(table, dict) and "file" in table:
                    path = self._file(f"obstacles[{i}].file", table["file"], stored.files)
                    names[str(path)] = table["file"]
                    table["file"] = str(path)
        return Resolved(document, names, key, target.scene)

    def _get(self, ident: str) -> _Stored:
        with self._lock:
            stored = self._scenes.get(ident)
            if stored is None:
                raise SceneNotFound(ident)
            self._scenes.move_to_end(ident)
            return stored

    def _stored(self, scenario: Any, files: dict[str, str] | None) -> _Stored:
        if isinstance(scenario, str):
            if scenario not in builtin_names():
                raise InputError(
                    "scenario",
                    scenario,
                    "no such built-in scenario (built-ins: "
                    f"{', '.join(builtin_names())}); send a scenario object "
                    "to plan another",
                )
            if files:
                raise InputError("files", "<files>", "a built-in scenario has its own files")
            return _Stored(_builtin_document(scenario), {}, True)
        if not isinstance(scenario, dict):
            raise InputError(
                "scenario",
                _kind(scenario),
                "must be a scenario (a JSON object) or a built-in scenario's name",
            )
        check_sizes(scenario, self.limits)
        return _Stored(scenario, self._write(files or {}), False)

    def _write(self, files: dict[str, str]) -> dict[str, Path]:
        """Request files decoded and written under their content's hash; name -> path."""
        if len(files) > self.limits.max_files:
            raise InputError(
                "files", f"<{len(files)} files>", f"at most {self.limits.max_files} files a request"
            )
        out: dict[str, Path] = {}
        for name, text in files.items():
            if not FILE_NAME.fullmatch(name) or ".." in name:
                raise InputError(
                    f"files.{name[:40]}",
                    name,
                    "must be a plain file name (letters, digits, '.', '_', '-'; no folders)",
                )
            try:
                data = base64.b64decode(text, validate=True)
            except (binascii.Error, ValueError):
                raise InputError(
                    f"files.{name}", f"<{len(text)} characters>", "must be base64 (RFC 4648)"
                ) from None
            folder = self.root / hashlib.sha256(data).hexdigest()[:32]
            path = folder / name
            if not path.is_file():
                folder.mkdir(parents=True, exist_ok=True)
                partial = folder / f".{name}.part"
                partial.write_bytes(data)
                partial.replace(path)
            out[name] = path
        return out

    def _file(self, field_name: str, name: Any, files: dict[str, Path]) -> Path:
        """Where the file an obstacle names is: a request file, or one in the data folder."""
        if not isinstance(name, str):
            raise InputError(field_name, name, "must be a string")
        if name in files:
            return files[name]
        if self.data_dir is not None:
            path = (self.data_dir / name).resolve()
            if path.is_relative_to(self.data_dir) and path.is_file():
                return path
            raise InputError(
                field_name,
                name,
                "is neither among the request's files nor a file inside the service's data folder",
            )
        sent = ", ".join(sorted(files)) or "none"
        raise InputError(
            field_name,
            name,
            "is not among the request's files (sent: "
            f"{sent}); the service reads no file a request names: send its "
            "content in 'files'",
        )

    def clear(self) -> None:
        """Forget every scene and delete the files (at shutdown)."""
        with self._lock:
            self._scenes.clear()
        shutil.rmtree(self.root, ignore_errors=True)


def check_sizes(document: dict[str, Any], limits: Limits) -> None:
    """Refuse a scenario larger than the service allows, before it is built.

    Raises:
        InputError: too many segments, disks or obstacles; a grid finer than allowed.
    """
    robot = document.get("robot")
    if isinstance(robot, dict):
        lengths = robot.get("segment_lengths")
        if isinstance(lengths, list) and len(lengths) > limits.max_segments:
            raise InputError(
                "robot.segment_lengths",
                f"<{len(lengths)} segments>",
                f"at most {limits.max_segments} segments on this service",
            )
        for name, most in (
            ("segments", limits.max_segments),
            ("disks_per_segment", limits.max_disks),
        ):
            value = robot.get(name)
            if isinstance(value, int) and not isinstance(value, bool) and value > most:
                raise InputError(f"robot.{name}", value, f"at most {most} on this service")
    obstacles = document.get("obstacles")
    if isinstance(obstacles, list):
        if len(obstacles) > limits.max_obstacles:
            raise InputError(
                "obstacles",
                f"<{len(obstacles)} obstacles>",
                f"at most {limits.max_obstacles} on this service",
            )
        for i, table in enumerate(obstacles):
            spacing = table.get("resolution") if isinstance(table, dict) else None
            if (
                isinstance(spacing, int | float)
                and not isinstance(spacing, bool)
                and spacing < limits.min_grid_resolution
            ):
                raise InputError(
                    f"obstacles[{i}].resolution",
                    spacing,
                    f"at least {limits.min_grid_resolution:g} mm on this service",
                )


@functools.lru_cache(maxsize=32)
def _builtin_document(name: str) -> dict[str, Any]:
    """A built-in scenario's document (read once; callers copy it before changing it)."""
    return scenario_to_dict(load_scenario(name))


def _digest(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, default=str, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _file_digest(path: Path) -> str:
    return path.parent.name


def _kind(value: Any) -> str:
    return "<array>" if isinstance(value, list) else repr(value)[:40]
