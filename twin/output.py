"""The one output contract: every file and folder a command writes goes through here (docs/design.md, Outputs).

1. Claimed before any work (:func:`claim_folder`, :func:`claim_file`): a lock
   beside the output (``.NAME.lock``, the writer's pid), held until the output
   is complete and renamed into place. A second writer of the same path is
   refused while the first runs; a killed writer's lock, temporary folder or
   file (named with its pid) is removed by the next claim of that path.
2. The project records what it wrote. A folder it writes carries a manifest,
   ``.twin-manifest.json``, of its files and their SHA-256; a single file it
   writes is recorded in its folder's manifest. A folder may be replaced
   only when each file in it is listed, with the same bytes, by the manifest
   of its own folder or of the nearest folder above it that has one (a run
   folder inside a paper's folder carries its own); a file only when its
   folder's manifest lists its bytes. Anything else at the path, a file of
   the user's, a file changed since, a folder without a manifest, a link, is
   refused with one line before any work, and left as it was. An empty
   folder holds nothing of anyone's and is taken.
3. Written into a temporary sibling (``.NAME.PID.*.partial`` /
   ``.NAME.PID.*.tmp``) and renamed into place only when complete, so a
   killed command leaves nothing that looks finished. Inside a folder being
   written, files are plain temporary writes: the folder's manifest, made
   when it is complete, records them.

twin.cli.run_main ends every command alike on Ctrl-C (exit 130) and SIGTERM
(exit 143), and releases every claim: the temporary outputs are removed as
the exception unwinds through :func:`atomic_dir` and :func:`atomic_file`.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from twin.errors import InputError

MANIFEST = ".twin-manifest.json"
MANIFEST_FORMAT = "twin-manifest 1"  # the manifest's "format": what makes the file ours
_NEVER = "it is never replaced: choose another --out, or move it away yourself"

_CLAIMED: set[Path] = set()  # output paths (absolute) this process holds the lock of
_BUILDING: set[Path] = set()  # temporary folders (absolute) this process is filling: atomic_dir's, paper's, ...


# ---- what the project wrote ----------------------------------------------------------------------

def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class _NotOurs(Exception):
    """What makes an existing output not the project's: the one line's reason."""


def _read_manifest(folder: Path) -> dict[str, str] | None:
    """{relative path: sha256} of `folder`'s manifest, None without one; _NotOurs for one that is not ours."""
    path = folder / MANIFEST
    if not os.path.lexists(path):
        return None
    try:
        if path.is_symlink() or not path.is_file():
            raise ValueError
        data = json.loads(path.read_text())
        files = data["files"]
        if data.get("format") != MANIFEST_FORMAT or not isinstance(files, dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in files.items()):
            raise ValueError
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        raise _NotOurs(f"its {MANIFEST} is not one twin wrote") from None
    return files


def _write_manifest(folder: Path, files: dict[str, str]) -> None:
    text = json.dumps({"format": MANIFEST_FORMAT, "files": dict(sorted(files.items()))}, indent=2) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{MANIFEST}.{os.getpid()}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, folder / MANIFEST)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _transient(name: str) -> tuple[str, int] | None:
    """(kind, pid) of a name this module gives a lock or a temporary output, else None."""
    if not name.startswith("."):
        return None
    if name.endswith(".lock"):
        return "lock", 0  # its pid is inside it
    for suffix in (".partial", ".tmp", ".old"):
        if name.endswith(suffix):
            parts = name[1:-len(suffix)].split(".")
            pids = [p for p in parts[1:] if p.isdigit()]
            return (suffix[1:], int(pids[0])) if pids else None
    return None


def _lock_owner(lock: Path) -> int:
    try:
        text = lock.read_text().strip()
    except (OSError, UnicodeDecodeError):
        return 0
    return int(text) if text.isdigit() else 0


def _busy(folder: Path) -> list[str]:
    """The names in `folder` of living writers' locks and temporary outputs (this process's included).

    Nothing is removed here: a dead writer's leftover inside a folder being judged is judged as any other file
    (a name like ours may be the user's); beside an output, _remove_leftovers removes those of that output only.
    """
    alive = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return alive
    for e in entries:
        kind = _transient(e.name)
        if kind is None:
            continue
        pid = _lock_owner(Path(e.path)) if kind[0] == "lock" else kind[1]
        if pid and (pid == os.getpid() or _alive(pid)):
            alive.append(e.name)
    return alive


def _unlisted(folder: Path) -> str | None:
    """The first thing in `folder` that no manifest of ours accounts for (with why), or None: it may be replaced."""
    # Each folder's files are judged by the manifest of the nearest folder at or above it (inside `folder`).
    stack: list[tuple[Path, dict[str, str]]] = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        busy = _busy(here)
        if busy:
            return f"{(here / busy[0]).relative_to(folder)}: another command is writing there"
        dirs.sort()
        while stack and stack[-1][0] != here and stack[-1][0] not in here.parents:
            stack.pop()
        try:
            own = _read_manifest(here)
        except _NotOurs as e:
            return f"{(here / MANIFEST).relative_to(folder)}: {e}"
        if own is not None:
            stack.append((here, own))
        for d in dirs:
            if (here / d).is_symlink():
                return f"{(here / d).relative_to(folder)}: a link"
        for name in sorted(files):
            if name == MANIFEST:
                continue
            path = here / name
            rel = path.relative_to(folder)
            if path.is_symlink() or not path.is_file():
                return f"{rel}: {'a link' if path.is_symlink() else 'not a plain file'}"
            if not stack:
                return f"{rel}: no {MANIFEST} lists it"
            base, listed = stack[-1]
            key = path.relative_to(base).as_posix()
            if key not in listed:
                return f"{rel}: no {MANIFEST} lists it"
            if sha256_file(path) != listed[key]:
                return f"{rel}: changed since twin wrote it"
    return None


def manifest_of(folder: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under `folder` that no manifest below it lists (the folder's own)."""
    files: dict[str, str] = {}
    for root, dirs, names in os.walk(folder):
        here = Path(root)
        if here != folder and (here / MANIFEST).is_file():
            dirs[:] = []  # a folder of ours with its own record (a run inside a paper's folder)
            continue
        dirs.sort()
        for name in sorted(names):
            if here == folder and name == MANIFEST:
                continue
            path = here / name
            if path.is_file() and not path.is_symlink():
                files[path.relative_to(folder).as_posix()] = sha256_file(path)
    return files


def _record(path: Path) -> None:
    """Add the file `path` (just renamed into place) to its folder's manifest, one writer at a time."""
    folder = path.parent
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # two commands recording files of one folder do not lose an entry
        try:
            files = _read_manifest(folder) or {}
        except _NotOurs:
            return  # checked at the claim; a manifest made meanwhile by someone else is theirs
        files[path.name] = sha256_file(path)
        _write_manifest(folder, files)
    finally:
        os.close(fd)


# ---- claims --------------------------------------------------------------------------------------

def _alive(pid: int) -> bool:
    """Whether the process runs (a zombie, killed but not yet reaped, does not)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):  # no /proc (macOS): kill's answer stands
        return True


def _lock_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.lock")


def _release(path: Path) -> None:
    key = Path(path).absolute()
    if key in _CLAIMED:
        _CLAIMED.discard(key)
        with contextlib.suppress(OSError):
            if _lock_path(key).read_text().strip() == str(os.getpid()):
                _lock_path(key).unlink()


def release_claims() -> None:
    """Give up every output this process holds (its command ended, whichever way)."""
    for key in list(_CLAIMED):
        _release(key)


def _glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def _remove_leftovers(path: Path) -> None:
    """The temporary folders and files of killed writers of `path` (their pid in the name, their process gone)."""
    for p in path.parent.glob(f".{_glob_escape(path.name)}.*"):
        kind = _transient(p.name)
        if kind is None or kind[0] == "lock" or not p.name.startswith(f".{path.name}.{kind[1]}."):
            continue
        if kind[1] != os.getpid() and not _alive(kind[1]):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    p.unlink()


def _lock(path: Path) -> None:
    """Hold `path` for this process (the lock file's O_EXCL create): a second writer is refused, not raced."""
    key = path.absolute()
    if key in _CLAIMED:
        return
    lock = _lock_path(path)
    if os.path.lexists(path.parent) and not path.parent.is_dir():
        raise InputError(f"{path}: {path.parent} is not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{path}: cannot make its folder ({e.strerror or e})") from None
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            try:
                age_s = time.time() - lock.stat().st_mtime
            except OSError:
                continue  # gone meanwhile: try again
            pid = _lock_owner(lock)
            # No pid yet: its writer is between creating the file and writing to it (for a few seconds at most).
            if (pid and pid != os.getpid() and _alive(pid)) or (not pid and age_s < 10.0):
                raise InputError(f"{path}: another command (process {pid or '?'}) is writing it; wait for it to end "
                                 f"(or, if no such command runs, remove {lock})") from None
            with contextlib.suppress(FileNotFoundError):  # its writer is gone: a killed command's
                lock.unlink()
            continue
        except OSError as e:  # a read-only or missing place: said now, not after the whole run
            raise InputError(f"{path}: cannot write there ({e.strerror or e})") from None
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        _CLAIMED.add(key)
        atexit.register(_release, key)
        _remove_leftovers(path)
        return
    raise InputError(f"{path}: cannot take its lock {lock}")


def _refuse_folder_kind(path: Path) -> None:
    """InputError for what is never a folder output, whatever it holds: a file, a link, the current folder or above."""
    if not os.path.lexists(path):
        return
    if path.is_symlink() or not path.is_dir():
        what = "a link" if path.is_symlink() else "a file"
        raise InputError(f"{path}: exists and is {what}, not a folder twin wrote; {_NEVER}")
    here = Path.cwd().resolve()
    if path.resolve() == here or path.resolve() in here.parents:
        raise InputError(f"{path}: is the current folder{'' if path.resolve() == here else ' or one above it'}; {_NEVER}")


def _refuse_folder(path: Path) -> None:
    """InputError unless `path` is absent, an empty folder, or a folder every file of which a manifest of ours lists."""
    _refuse_folder_kind(path)
    if not os.path.lexists(path):
        return
    why = _unlisted(path)
    if why is not None:
        raise InputError(f"{path}: holds what twin did not write ({why}); {_NEVER}")


def _refuse_file(path: Path) -> None:
    """InputError unless `path` is absent or a plain file whose bytes its folder's manifest lists."""
    if not os.path.lexists(path):
        return
    if path.is_symlink() or not path.is_file():
        what = "a link" if path.is_symlink() else "a folder" if path.is_dir() else "not a plain file"
        raise InputError(f"{path}: exists and is {what}; {_NEVER}")
    try:
        listed = (_read_manifest(path.parent) or {}).get(path.name)
    except _NotOurs as e:
        raise InputError(f"{path}: exists, and {path.parent} is not a folder of twin's ({e}); {_NEVER}") from None
    if listed is None:
        raise InputError(f"{path}: exists and twin did not write it (no {MANIFEST} beside it lists it); {_NEVER}")
    if sha256_file(path) != listed:
        raise InputError(f"{path}: exists and has changed since twin wrote it; {_NEVER}")


def _check_manifest_place(path: Path) -> None:
    """A single file's folder must be able to take our record of it (no manifest there that is not ours)."""
    try:
        _read_manifest(path.parent)
    except _NotOurs as e:
        raise InputError(f"{path}: {path.parent} holds a {MANIFEST} that is not twin's ({e}); {_NEVER}") from None


def _inside_building(path: Path) -> bool:
    key = path.absolute()
    return any(b == key or b in key.parents for b in _BUILDING)


def _refuse_inputs(path: Path, inputs) -> None:
    """An output is never one of the command's own inputs, nor a folder holding one (compare a b --out a)."""
    out = path.resolve()
    for given in inputs:
        if given is None:
            continue
        source = Path(given).resolve()
        if out == source or out in source.parents:
            raise InputError(f"{path}: {'is' if out == source else 'holds'} {given}, which this command reads; "
                             f"choose another --out")


def claim_folder(path: str | Path, inputs=()) -> Path:
    """Refuse, before any work, a folder output that would replace what the project did not write; then hold it.

    `path` may be new, an empty folder, or a folder this project wrote whose
    files are all as its manifests list them. Anything else, a file, a link,
    `.`, a folder of the user's own files or one edited since, or one that
    holds one of `inputs` (the paths the command reads), is refused with one
    line. Held by this process until atomic_dir has written it.
    """
    path = Path(path)
    _refuse_inputs(path, inputs)
    _refuse_folder_kind(path)
    _lock(path)
    try:
        _refuse_folder(path)  # held: nothing else writes it while it is judged
    except BaseException:
        _release(path)
        raise
    return path


def claim_file(path: str | Path, inputs=()) -> Path:
    """Refuse, before any work, a single output file that would replace what the project did not write; then hold it.

    `path` may be new or a file this project wrote there, byte for byte as its
    folder's manifest records it, and none of `inputs`.
    """
    path = Path(path)
    _refuse_inputs(path, inputs)
    if not path.absolute().parent.is_dir():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    _lock(path)
    try:
        _refuse_file(path)
        _check_manifest_place(path)
    except BaseException:
        _release(path)
        raise
    return path


def check_file(path: str | Path) -> Path:
    """claim_file's refusal without its lock, for a file a helper process of the command writes (the --rrd
    recording: the helper claims it then). A folder not yet made holds nothing to refuse."""
    path = Path(path)
    if path.absolute().parent.is_dir():
        _refuse_file(path)
        _check_manifest_place(path)
    return path


def hold(path: str | Path) -> Path:
    """Only the lock of claim_folder, for an output with a rule of its own that grows rather than being replaced
    (a dataset's folder: twin.data.dataset.check_root says what it may hold)."""
    path = Path(path)
    _lock(path)
    return path


def check_space(path: str | Path, bytes_needed: float, what: str) -> None:
    """Refuse, before any work, an output that cannot fit in the free space where `path` goes."""
    place = Path(path).absolute().parent
    while not place.exists() and place != place.parent:
        place = place.parent
    try:
        free = shutil.disk_usage(place).free
    except OSError:
        return  # nothing to measure it against: the write itself will say
    if bytes_needed > free:
        raise InputError(f"{path}: {what} would write about {_gb(bytes_needed)}, more than the {_gb(free)} free in {place}")


def _gb(n_bytes: float) -> str:
    return f"{n_bytes / 1e9:.3g} GB"


# ---- writing -------------------------------------------------------------------------------------

_UMASK_LOCK = threading.Lock()  # os.umask only reads by writing: files written side by side must not interleave


def _umask() -> int:
    with _UMASK_LOCK:
        mask = os.umask(0)
        os.umask(mask)
    return mask


@contextlib.contextmanager
def building(folder: str | Path) -> Iterator[Path]:
    """Mark `folder` as being written by this process: the files put in it are recorded by its manifest, later."""
    key = Path(folder).absolute()
    _BUILDING.add(key)
    try:
        yield Path(folder)
    finally:
        _BUILDING.discard(key)


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; when the block ends, write its manifest and rename it to `path`.

    The claim is taken first (claim_folder: refused before any work when
    `path` holds what the project did not write). An existing `path` is
    replaced only after the new folder is complete, and only if it is still
    the project's at that moment; a killed command leaves only a dot-named
    temporary folder, which the next writer of `path` removes.
    """
    path = claim_folder(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".partial", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        with building(tmp):
            yield tmp
        _write_manifest(tmp, manifest_of(tmp))
        if os.path.lexists(path):
            _refuse_folder(path)  # something of the user's put there meanwhile stays
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".old", dir=path.parent))
            os.replace(path, old / path.name)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        _release(path)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling path for a writer that wants a path (rerun's save, a streamed CSV); see atomic_file."""
    path = Path(path)
    inside = _inside_building(path)
    if not inside:
        claim_file(path)
    elif not path.parent.exists():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes the file 0600; give it the mode a plain open() would
        yield Path(tmp)
        if not inside:
            _refuse_file(path)  # a file of the user's put there meanwhile stays
        os.replace(tmp, path)
        if not inside:
            _record(path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        if not inside:
            _release(path)


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w") -> Iterator:
    """Open a temporary sibling of `path`; rename it into place only when the block ends without an error.

    Inside a folder being written (atomic_dir's), that is all; anywhere else
    the file is a single output: claimed (claim_file's rule; a caller claims
    it before its work), and recorded in its folder's manifest once in place.
    """
    with atomic_path(path) as tmp, open(tmp, mode) as f:
        yield f
