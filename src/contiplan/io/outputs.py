"""Writing outputs: every file and folder contiplan writes goes through here.

Two rules for every command that writes:

* **atomic**: a file is written to a temporary name beside it, flushed and renamed over the
  target; a folder is built beside its target and renamed into place. An error or Ctrl-C
  leaves the target as it was, never half-written.
* **never over what contiplan did not write** unless told (``force``, the commands'
  ``--force``): an existing *file* is replaced only when it is recognisably contiplan's
  (its first line carries one of :data:`SIGNATURES`), an existing *folder* only when it is
  empty or holds contiplan's :data:`MANIFEST`. Anything else is bad input naming the flag.

Every folder gets the same manifest, ``report.json`` (:func:`manifest`): ``generator``
(``"contiplan"``), ``version``, ``kind`` (what wrote it: ``plan-report``, ``demo``,
``figures``, ``simulation``, ``bench``, ``bench-kernels``), ``created`` (UTC, ISO 8601),
what the command adds, and ``files``: every file's path relative to the folder with its
size in bytes.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from contiplan.errors import InputError

#: The manifest of every folder contiplan writes.
MANIFEST = "report.json"
#: The manifest's ``generator``.
GENERATOR = "contiplan"
#: How the first line of a file contiplan wrote begins: CSV and log comments, the ompl log,
#: JSON objects whose first key says so.
SIGNATURES = ("# contiplan", "contiplan version", '{"format": "contiplan',
              '{"generator": "contiplan')  # fmt: skip


#: Temporary files and folders of the writes in progress (removed by :func:`discard_partial`).
_PARTIAL: set[Path] = set()
#: Folders being replaced: the old one's temporary name -> the target's name.
_REPLACING: dict[Path, Path] = {}


def discard_partial() -> None:
    """Remove the temporary files and folders of every write in progress, and put back an
    old folder that was being replaced: what the command line's Ctrl-C handler calls
    (:mod:`contiplan.cli.interrupts`) before it ends the process. A target only ever
    appears by a rename, so afterwards nothing half-written is left."""
    for temp in list(_PARTIAL):
        if temp.is_dir():
            shutil.rmtree(temp, ignore_errors=True)
        else:
            temp.unlink(missing_ok=True)
    for old, target in list(_REPLACING.items()):
        if old.exists() and not target.exists():
            os.rename(old, target)  # interrupted between the two renames: keep the old one
        elif old.exists():
            shutil.rmtree(old, ignore_errors=True)


def contiplan_version() -> str:
    """The installed contiplan's version, or ``"unknown"``."""
    try:
        return version("contiplan")
    except PackageNotFoundError:
        return "unknown"


def is_ours(path: Path) -> bool:
    """True when the file's first line carries one of :data:`SIGNATURES`."""
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            first = handle.readline(512)
    except OSError:
        return False
    return first.startswith(SIGNATURES)


def is_our_folder(path: Path) -> bool:
    """True when the folder is empty or holds a manifest contiplan wrote."""
    if not any(path.iterdir()):
        return True
    try:
        written = json.loads((path / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(written, dict) and written.get("generator") == GENERATOR


def check_file(path: str | os.PathLike[str], flag: str = "--out", force: bool = False) -> Path:
    """The absolute path of a file that may be written; InputError naming ``flag`` if it is
    a folder, its folder does not exist, or it exists and is not contiplan's (unless
    ``force``). Commands call it before their work, so a bad target fails at once."""
    target = Path(path).absolute()
    if target.is_dir():
        raise InputError(flag, str(path), "is a folder, not a file")
    if not target.parent.is_dir():
        raise InputError(flag, str(path), f"its folder {target.parent} does not exist")
    if target.exists() and not force and not is_ours(target):
        raise InputError(flag, str(path),
                         "exists and was not written by contiplan: not replacing it "
                         "(--force to replace it)")  # fmt: skip
    return target


def check_folder(path: str | os.PathLike[str], flag: str = "--out", force: bool = False) -> Path:
    """The absolute path of a folder that may be written; InputError naming ``flag`` if it
    is a file, or a folder that is neither empty nor contiplan's (unless ``force``)."""
    target = Path(path).absolute()
    if target.exists():
        if not target.is_dir():
            raise InputError(flag, str(path), "exists and is not a folder")
        if not force and not is_our_folder(target):
            raise InputError(flag, str(path),
                             f"exists and is not a contiplan folder (no {MANIFEST}): not "
                             "replacing it (--force to replace it)")  # fmt: skip
    return target


def write_text(
    path: str | os.PathLike[str], text: str, flag: str = "--out", force: bool = False
) -> Path:
    """Write ``text`` to ``path`` atomically (see the module docstring); its absolute path."""
    return write_with(path, lambda temp: temp.write_text(text, encoding="utf-8"), flag, force)


def write_with(
    path: str | os.PathLike[str],
    write: Callable[[Path], object],
    flag: str = "--out",
    force: bool = False,
) -> Path:
    """Call ``write(temporary path)``, then rename it over ``path``; its absolute path."""
    target = check_file(path, flag, force)
    handle, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(handle)
    temp = Path(name)
    _PARTIAL.add(temp)
    try:
        write(temp)
        with open(temp, "rb+") as written:
            os.fsync(written.fileno())
        os.chmod(temp, 0o644)  # mkstemp's files are private; an output is for reading
        os.replace(temp, target)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
    finally:
        _PARTIAL.discard(temp)
    return target


def manifest(kind: str, **fields: Any) -> dict[str, Any]:
    """The manifest of a folder of this ``kind``, without its ``files`` (added on writing)."""
    created = datetime.now(UTC).isoformat(timespec="seconds")
    return {"generator": GENERATOR, "version": contiplan_version(), "kind": kind,
            "created": created, **fields}  # fmt: skip


def write_manifest(folder: Path, content: Mapping[str, Any]) -> dict[str, Any]:
    """Write ``folder/report.json``: ``content`` with every file and its size [bytes]."""
    from contiplan.io.records import record_json

    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST)
    done = {**content, "files": {str(p.relative_to(folder)): p.stat().st_size for p in files}}
    (folder / MANIFEST).write_text(record_json(done), encoding="utf-8")
    return done


@contextlib.contextmanager
def atomic_folder(
    path: str | os.PathLike[str],
    content: Mapping[str, Any] | None = None,
    flag: str = "--out",
    force: bool = False,
) -> Iterator[Path]:
    """Build a folder atomically: yields an empty temporary folder beside ``path``, writes
    the manifest ``content`` (default: kind ``"report"``) when the caller is done, then
    renames the folder to ``path``. On any error (or interrupt) the temporary folder is
    removed and ``path`` is left as it was; an existing ``path`` is replaced only when the
    new folder is complete, and only if :func:`check_folder` allows it."""
    target = check_folder(path, flag, force)
    target.parent.mkdir(parents=True, exist_ok=True)
    building = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial",
                                     dir=target.parent))  # fmt: skip
    _PARTIAL.add(building)
    try:
        yield building
        if not (building / MANIFEST).exists():
            write_manifest(building, content if content is not None else manifest("report"))
        os.chmod(building, 0o755)  # mkdtemp's folders are private; an output is for reading
        if target.exists():
            old = building.with_suffix(".old")
            _REPLACING[old] = target
            os.rename(target, old)
            os.rename(building, target)
            shutil.rmtree(old, ignore_errors=True)
            del _REPLACING[old]
        else:
            os.rename(building, target)
    except BaseException:
        shutil.rmtree(building, ignore_errors=True)
        old = building.with_suffix(".old")
        if _REPLACING.pop(old, None) is not None and old.exists() and not target.exists():
            os.rename(old, target)  # the new folder could not take its place: the old stays
        raise
    finally:
        _PARTIAL.discard(building)
