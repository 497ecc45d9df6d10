"""Shared plumbing for the command lines: one-line errors and atomic writes.

Every command answers bad input with one line on stderr and exit status 2,
never a traceback, and never leaves a half-written output behind (docs/design.md).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from twin.errors import InputError

EXIT_BAD_INPUT = 2


def run_main(main: Callable[[list[str] | None], int | None], argv: list[str] | None = None) -> int:
    """Run a command's main(), mapping InputError to one line and exit 2."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)  # twin/__init__.py's start-up handler ends here
    try:
        return int(main(argv) or 0)
    except InputError as e:
        print(f"{prog_name()}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted; nothing was written", file=sys.stderr)
        return 130
    finally:
        release_claims()  # a command that stopped early holds no output's lock


def prog_name() -> str:
    """The command as the user typed it: ``twin-run`` (a console script), ``twin.run`` (python -m), else the script's name."""
    script = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    if script.startswith("twin-"):
        return script
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name:  # python -m twin.run, python -m twin.filters (its __main__.py)
        return spec.name.removesuffix(".__main__")
    return script or "twin"


class Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one InputError line (exit 2 through run_main) like every other bad input."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("prog", prog_name())  # "usage: twin.run ...", not "usage: run.py ..."
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        raise InputError(f"{message} (see --help)")


def seed(text: str) -> int:
    """An argparse type: a seed is a whole number >= 0 (numpy's SeedSequence takes no negative entropy)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a seed is a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed is a whole number >= 0, got {value}")
    return value


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w") -> Iterator:
    """Open a temporary sibling of `path`; rename it into place only on success."""
    path = Path(path)
    if path.parent and not path.parent.exists():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would.
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, mode) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


_UMASK_LOCK = threading.Lock()  # os.umask only reads by writing: files written side by side must not interleave


def _umask() -> int:
    with _UMASK_LOCK:
        mask = os.umask(0)
        os.umask(mask)
    return mask


RUN_MARKER = "meta.json"  # a run folder's: twin.run, capture, import_log and the synthetic fixtures write it
RUN_SOURCES = ("twin", "hardware")  # the meta.json "source" of the run folders this project writes


def _ours(path: Path, marker: str) -> bool:
    """Whether the folder is an output of this project of the kind that writes `marker`."""
    f = path / marker
    if not f.is_file() or f.is_symlink():
        return False
    if marker != RUN_MARKER:
        return True
    import json

    try:
        meta = json.loads(f.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("source") in RUN_SOURCES


_CLAIMED: set[Path] = set()  # output paths this process holds the lock of


def _alive(pid: int) -> bool:
    """Whether the process runs (a zombie, killed but not yet reaped, does not)."""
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


def _partial_prefix(path: Path, pid: int) -> str:
    return f".{path.name}.{pid}."


def _release(path: Path) -> None:
    key = path.absolute()
    if key in _CLAIMED:
        _CLAIMED.discard(key)
        with contextlib.suppress(OSError):
            if _lock_path(path).read_text().strip() == str(os.getpid()):
                _lock_path(path).unlink()


def release_claims() -> None:
    """Give up every output this process holds (its command ended, whichever way)."""
    for key in list(_CLAIMED):
        _release(key)


def _remove_stale_partials(path: Path) -> None:
    """The temporary folders of writers of `path` that were killed (their process is gone)."""
    for p in path.parent.glob(f".{_glob_escape(path.name)}.*.partial"):
        pid = p.name[len(path.name) + 2:].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)


def _glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def _claim(path: Path) -> None:
    """Hold `path` for this process until its output is complete: a second command writing
    the same --out at the same time is refused, not raced (the lock file's O_EXCL create)."""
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
                text, age_s = lock.read_text().strip(), time.time() - lock.stat().st_mtime
            except (OSError, UnicodeDecodeError):
                continue  # gone meanwhile: try again
            pid = int(text) if text.isdigit() else 0
            # No pid yet: its writer is between creating the file and writing to it (for a few seconds at most).
            if (pid and pid != os.getpid() and _alive(pid)) or (not pid and age_s < 10.0):
                raise InputError(f"{path}: another command (process {pid or '?'}) is writing it; wait for it to end "
                                 f"(or, if no such command runs, remove {lock})") from None
            with contextlib.suppress(FileNotFoundError):  # its writer is gone: a killed run's
                lock.unlink()
            continue
        except OSError as e:  # a read-only or missing place: said now, not after the whole run
            raise InputError(f"{path}: cannot write there ({e.strerror or e})") from None
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        _CLAIMED.add(key)
        atexit.register(_release, path)
        _remove_stale_partials(path)
        return
    raise InputError(f"{path}: cannot take its lock {lock}")


def check_out(path: str | Path, marker: str = RUN_MARKER) -> Path:
    """Refuse an output folder that would replace something this project did not write, and claim it.

    `path` may be new, or a folder this kind of command wrote before (its
    `marker` file says so; a run folder's meta.json must name a source of
    this project's), which atomic_dir replaces once the new one is complete.
    Anything else, a file, a link, `.`, a folder of runs or of the user's own
    files, is refused with one line: called before any work starts. The path
    is then held by this process until atomic_dir has written it (another
    command writing it meanwhile is refused), and the temporary folders of
    killed writers of it are removed.
    """
    path = Path(path)
    if not os.path.lexists(path):
        _claim(path)
        return path
    if path.is_symlink() or not path.is_dir() or not _ours(path, marker) or path.resolve() == Path.cwd().resolve():
        what = "a file" if path.is_file() and not path.is_symlink() else "a link" if path.is_symlink() else "a folder"
        raise InputError(f"{path}: exists and is {what} this command did not write (no {marker} of its own); "
                         "it is never replaced: choose another --out, or move it away yourself")
    _claim(path)
    return path


def _gb(n_bytes: float) -> str:
    return f"{n_bytes / 1e9:.3g} GB"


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


@contextlib.contextmanager
def atomic_dir(path: str | Path, marker: str = RUN_MARKER) -> Iterator[Path]:
    """Yield a temporary sibling folder; rename it to `path` only when complete.

    A killed run leaves only a dot-named temporary folder, never one that looks
    finished. An existing `path` is replaced only after the new one is
    complete, and only when check_out accepts it (checked again at the
    replacement: nothing the user made is ever removed).
    """
    path = check_out(path, marker)
    # The writer's pid in the name: a later writer removes the folder once that process is gone.
    tmp = Path(tempfile.mkdtemp(prefix=_partial_prefix(path, os.getpid()), suffix=".partial", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        if os.path.lexists(path):
            check_out(path, marker)
            old = path.with_name(f".{path.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        _release(path)
