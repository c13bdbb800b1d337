"""Writing results: one atomic file writer, and output folders published whole or not at all.

:func:`write_atomic` writes one file through a unique temporary file and a rename.

:class:`OutputFolder` builds a whole result aside and publishes it in one step. The new files are
written into a fresh hidden sibling of the target (same file system), with ``manifest.json``
(every file's size and SHA-256) and fsynced; then the sibling takes the target's place by one
``rename`` (no previous result) or one ``renameat2(RENAME_EXCHANGE)`` (Linux: the two directory
entries are swapped atomically), and the previous result is deleted. POSIX renames within one file
system are atomic, so whatever kills the process (kill -9, SIGINT, a full disk), the target holds
either the complete previous result or the complete new one, never a mix and never stale files of
an older run; what a killed run leaves is a hidden ``.NAME.tmp-*`` sibling, removed by the next run.
A lock (``flock`` on a hidden ``.NAME.lock`` sibling) refuses a second run into the same folder
while one is writing.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable
from contextlib import contextmanager
from pathlib import Path

from ..errors import UsageError

_UMASK = os.umask(0)
os.umask(_UMASK)

#: Folders no result may be written into.
_FORBIDDEN = (Path("/proc"), Path("/sys"), Path("/dev"))
MANIFEST = "manifest.json"


@contextmanager
def open_atomic(path: str | Path):
    """A binary file to write ``path`` through: a unique temporary file in the same folder,
    renamed onto ``path`` when the block ends normally and removed when it raises, so a reader
    never sees half a file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_atomic(path: str | Path, data: str | bytes | Iterable[str | bytes]) -> Path:
    """Write ``data`` (text as UTF-8 with ``\\n`` line ends, bytes, or an iterable of either,
    written part by part so a file larger than memory never is in memory) to ``path`` through
    :func:`open_atomic`. Returns the path."""
    parts = [data] if isinstance(data, (str, bytes, bytearray)) else data
    with open_atomic(path) as f:
        for part in parts:
            f.write(part.encode("utf-8") if isinstance(part, str) else part)
    return Path(path)


def append_file(dst, src_path: str | Path, size: int) -> None:
    """Append the ``size`` bytes of the file ``src_path`` to the open binary file ``dst``, copied
    by the kernel (``copy_file_range``; through a buffer where the system has no such call)."""
    dst.flush()  # its buffered bytes first: the copy writes at the descriptor's position
    with open(src_path, "rb") as src:
        left = size
        try:
            while left:
                n = os.copy_file_range(src.fileno(), dst.fileno(), left)  # advances both positions
                if n == 0:
                    raise OSError(f"{src_path}: {left} bytes short")
                left -= n
        except (AttributeError, OSError) as exc:
            if isinstance(exc, OSError) and exc.errno not in (errno.EXDEV, errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):
                raise
            src.seek(size - left)
            shutil.copyfileobj(src, dst)


def check_output_path(flag: str, text: str) -> Path:
    """The output folder named by a flag, or a UsageError naming the flag, the path and why."""
    if not text or not text.strip():
        raise UsageError(f"{flag}: an output folder is needed (got an empty path)")
    path = Path(text).expanduser().absolute()
    if any(path == f or f in path.parents for f in _FORBIDDEN):
        raise UsageError(f"{flag}: {text}: results cannot be written under /{path.parts[1]}")
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag}: {text}: exists and is not a folder")
    ancestor = path
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(f"{flag}: {text}: {ancestor} is a file, not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise UsageError(f"{flag}: {text}: {ancestor} is not writable")
    return path


def check_free_space(flag: str, path: Path, need_bytes: float) -> None:
    """A UsageError naming the flag when the file system that will hold ``path`` has less than
    ``need_bytes`` free (checked before the work starts, not discovered half-way)."""
    ancestor = path
    while not ancestor.exists():
        ancestor = ancestor.parent
    free = shutil.disk_usage(ancestor).free
    if need_bytes > free:
        raise UsageError(f"{flag}: {path}: the result needs about {need_bytes / 1e9:.3g} GB, "
                         f"{free / 1e9:.3g} GB are free there")


def _digest(path: Path) -> dict:
    """Size and SHA-256 of a file, read in blocks (a table of gigabytes is never in memory)."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
            size += len(block)
    return {"bytes": size, "sha256": h.hexdigest()}


def manifest(folder: Path) -> dict:
    """Size and SHA-256 of every file of a folder (the manifest itself excluded)."""
    return {"files": {p.name: _digest(p) for p in sorted(folder.iterdir()) if p.name != MANIFEST and p.is_file()}}


def verify_folder(folder: str | Path) -> list[str]:
    """Problems of a published folder against its manifest (empty: complete and intact)."""
    folder = Path(folder)
    try:
        listed = json.loads((folder / MANIFEST).read_text())["files"]
    except (OSError, ValueError, KeyError) as exc:
        return [f"{folder}: no readable manifest ({exc})"]
    actual = manifest(folder)["files"]
    problems = [f"{name}: missing" for name in listed if name not in actual]
    problems += [f"{name}: not in the manifest" for name in actual if name not in listed]
    problems += [f"{name}: size or checksum differs" for name in listed if name in actual and actual[name] != listed[name]]
    return problems


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two directory entries (Linux renameat2 RENAME_EXCHANGE); False where the
    system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class OutputFolder:
    """A result folder built aside and published whole (see the module docstring).

    Use as ``with OutputFolder(path) as out: write_atomic(out.path / "a.csv", text)``; the folder
    is published when the block ends normally and discarded when it raises.
    """

    def __init__(self, target: Path):
        self.target = Path(target)
        self.path: Path | None = None
        self._lock = None

    def __enter__(self) -> OutputFolder:
        parent = self.target.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._lock = open(parent / f".{self.target.name}.lock", "a")  # noqa: SIM115 (held until __exit__)
        except OSError as exc:
            raise UsageError(f"--out: {self.target}: cannot write there ({exc.strerror})") from None
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            raise UsageError(f"--out: {self.target}: another vrbopt run is writing this folder") from None
        for stale in parent.glob(f".{self.target.name}.tmp-*"):  # left by a killed run
            shutil.rmtree(stale, ignore_errors=True)
        self.path = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.tmp-", dir=parent))
        os.chmod(self.path, 0o777 & ~_UMASK)
        return self

    def __exit__(self, kind, value, traceback) -> None:
        try:
            if kind is None:
                self._publish()
        finally:
            if self.path is not None and self.path.exists():
                shutil.rmtree(self.path, ignore_errors=True)
            if self._lock is not None:
                fcntl.flock(self._lock, fcntl.LOCK_UN)
                self._lock.close()

    def _publish(self) -> None:
        write_atomic(self.path / MANIFEST, json.dumps(manifest(self.path), indent=2) + "\n")
        for p in self.path.iterdir():
            with open(p, "rb") as f:
                os.fsync(f.fileno())
        _fsync_dir(self.path)
        if not self.target.exists():
            os.rename(self.path, self.target)
        elif not _exchange(self.path, self.target):
            # no atomic exchange here: move the old result aside first (a short window without it)
            old = self.target.with_name(f".{self.target.name}.tmp-old-{os.getpid()}")
            os.rename(self.target, old)
            os.rename(self.path, self.target)
            self.path = old
        _fsync_dir(self.target.parent)
