"""Writing results: one atomic file writer, and output folders published whole or not at all.

:func:`write_atomic` writes one file through a unique temporary file and a rename.

:class:`OutputFolder` builds a whole result aside and publishes it in one step, and never touches
what vrbopt did not write:

- **Whose folder.** ``--out DIR`` is created, or replaced only when it holds a vrbopt result: a
  ``manifest.json`` of ours listing every entry of the folder, each a plain file of the listed size.
  Anything else (a user's file, a subfolder, a changed file) is refused with exit 2 naming it,
  unless ``--force``. The working folder, the spec's folder and their ancestors are refused always.
  A symlinked ``--out`` is resolved once: the result is published at the link's target.
- **Staging.** The new files are written into ``.NAME.vrbopt-XXXXXXXXXXXX/result``, a hidden
  sibling of the target (same file system) whose marker file ``.vrbopt-staging`` names the target
  and is ``flock``-ed by the run for its whole life: the lock lives inside the staging area, so
  nothing else is ever created beside the result. Publishing fsyncs the files and swaps
  ``result`` with the target by one ``renameat2(RENAME_EXCHANGE)`` (Linux) or one ``rename``
  (no previous result); the previous result is then inside the staging area, which is removed.
  The manifest's digests of files this process wrote are taken as they were written (nothing
  else writes in the locked staging area), so a gigabyte table is not read again to publish it.
  POSIX renames within one file system are atomic, so whatever kills the process the target
  holds the complete previous result or the complete new one.
- **Cleanup.** A run removes only staging areas it can prove are vrbopt's and dead: the exact
  name pattern (the target's name escaped, never a glob of user text), a real folder, a marker of
  ours naming this target, and a lock nobody holds (a killed run's). A live one means another run
  is writing the same folder: the younger run is refused.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import hashlib
import json
import mmap
import os
import re
import secrets
import shutil
import tempfile
import time
from collections.abc import Iterable
from contextlib import contextmanager
from functools import lru_cache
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
    never sees half a file. The file's ``name`` is the temporary file's path."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with open(tmp, "wb", opener=lambda _path, _flags: fd) as f:  # the file mkstemp made; named
            yield f
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_atomic(path: str | Path, data: str | bytes | memoryview | Iterable[str | bytes | memoryview]) -> Path:
    """Write ``data`` (text as UTF-8 with ``\\n`` line ends, bytes, or an iterable of either,
    written part by part so a file larger than memory never is in memory) to ``path`` through
    :func:`open_atomic`; every :data:`WRITEBACK_BYTES` are handed to the disk as they are
    written, and the file's digest is remembered (:func:`remember_digest`). Returns the path."""
    parts = [data] if isinstance(data, (str, bytes, bytearray, memoryview)) else data
    with open_atomic(path) as f:
        sink = HashedWriter(f)
        for part in parts:
            sink.write(part.encode("utf-8") if isinstance(part, str) else part)
    sink.remember(path)
    return Path(path)


class HashedWriter:
    """Sequential writes to the file ``f`` of :func:`open_atomic` (by :func:`write_atomic`, or by a
    library such as pyarrow's ParquetWriter), while their SHA-256 is taken (the manifest need not
    read them again) and every :data:`WRITEBACK_BYTES` are handed to the disk; call
    :meth:`remember` once the file is in its place."""

    def __init__(self, f):
        self._f = f
        self._digest = hashlib.sha256()
        self._handed = 0
        self.size = 0

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        self._f.write(view)
        self._digest.update(view)
        self.size += view.nbytes
        if self.size - self._handed >= WRITEBACK_BYTES:  # a big table's part: to the disk now
            self._f.flush()
            start_writeback(self._f.fileno(), self._handed, self.size - self._handed)
            self._handed = self.size
        return view.nbytes

    def tell(self) -> int:
        return self.size

    def flush(self) -> None:
        self._f.flush()

    @property
    def closed(self) -> bool:
        return self._f.closed

    def close(self) -> None:  # the file is open_atomic's to close (and rename)
        self._f.flush()

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def readable(self) -> bool:
        return False

    def remember(self, path: str | Path) -> None:
        """Remember the digest of what was written for ``path`` (:func:`remember_digest`)."""
        remember_digest(path, self.size, self._digest)


#: Bytes written before :class:`HashedWriter` hands them to the disk (:func:`start_writeback`).
WRITEBACK_BYTES = 8 << 20


def check_output_path(flag: str, text: str, protect: Iterable[Path] = (), force: bool = False) -> Path:
    """The output folder named by a flag, resolved once (symlinks followed), or a UsageError
    naming the flag, the path and why. ``protect``: paths (the spec) whose folders must not be the
    output or inside it; the working folder is always protected. Without ``force``, an existing
    folder must hold a vrbopt result (:func:`foreign_entries`)."""
    if not text or not text.strip():
        raise UsageError(f"{flag}: an output folder is needed (got an empty path)")
    path = Path(os.path.realpath(Path(text).expanduser()))
    if any(path == f or f in path.parents for f in _FORBIDDEN):
        raise UsageError(f"{flag}: {text}: results cannot be written under /{path.parts[1]}")
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag}: {text}: exists and is not a folder")
    guarded = [(Path.cwd().resolve(), "the working folder")]
    guarded += [(Path(os.path.realpath(p)).parent, f"the folder of {p}") for p in protect]
    for folder, what in guarded:
        if path == folder or path in folder.parents:
            where = "is" if path == folder else "holds"
            raise UsageError(f"{flag}: {text}: {where} {what}; results go into a folder of their own")
    ancestor = path
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(f"{flag}: {text}: {ancestor} is a file, not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise UsageError(f"{flag}: {text}: {ancestor} is not writable")
    if not force:
        refuse_foreign(flag, text, path)
    return path


def foreign_entries(folder: Path) -> list[str]:
    """The entries of ``folder`` that are not a vrbopt result's (empty: a missing or empty folder,
    or one whose manifest of ours lists exactly its files, each a plain file of the listed size).
    Subfolders end in ``/``; a listed file of another size is ``name (changed)``."""
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except FileNotFoundError:
        return []
    try:
        data = json.loads((folder / MANIFEST).read_text())
        listed = data["files"] if isinstance(data, dict) and isinstance(data.get("files"), dict) else None
    except (OSError, ValueError, UnicodeDecodeError):
        listed = None
    foreign = []
    for e in entries:
        if listed is not None and e.name == MANIFEST and e.is_file(follow_symlinks=False):
            continue
        if e.is_dir(follow_symlinks=False):
            foreign.append(e.name + "/")
        elif listed is None or e.name not in listed or not e.is_file(follow_symlinks=False):
            foreign.append(e.name)
        elif not isinstance(listed[e.name], dict) or e.stat(follow_symlinks=False).st_size != listed[e.name].get("bytes"):
            foreign.append(f"{e.name} (changed)")
    return foreign


def refuse_foreign(flag: str, text: str | Path, path: Path) -> None:
    """A UsageError when ``path`` holds anything vrbopt did not write (see :func:`foreign_entries`)."""
    foreign = foreign_entries(path)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise UsageError(f"{flag}: {text}: holds {len(foreign)} entr{'y' if len(foreign) == 1 else 'ies'} vrbopt "
                         f"did not write ({shown}); nothing was changed: choose another folder, or --force to "
                         "replace it")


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


#: Digests of files this process wrote, by (device, inode): the path, size and times the file had
#: then, and its manifest entry. The manifest takes a file's entry from here while the file is
#: unchanged (a gigabyte table then is not read again to publish it); verification always reads.
_WRITTEN: dict[tuple[int, int], tuple[tuple, dict]] = {}


def _identity(path: str | Path, st: os.stat_result) -> tuple:
    """What changes when a file is written to, truncated, renamed, linked or its mode changed, and
    where it is (an inode number freed by a deletion is given to the next new file)."""
    return os.path.realpath(path), st.st_size, st.st_mtime_ns, st.st_ctime_ns


def remember_digest(path: str | Path, size: int, digest) -> None:
    """Remember the SHA-256 ``digest`` (a hashlib object) of the ``size`` bytes just written to
    ``path``, for :func:`manifest`; call it once the file is in its place and complete."""
    st = os.stat(path)
    if st.st_size == size:  # anything else is not the file that was hashed: it is read instead
        _WRITTEN[(st.st_dev, st.st_ino)] = (_identity(path, st), {"bytes": size, "sha256": digest.hexdigest()})


def _digest(path: Path, remembered: bool = True) -> dict:
    """Size and SHA-256 of a file, read in blocks (a table of gigabytes is never in memory), or,
    with ``remembered``, as this process wrote it while it is unchanged (:func:`remember_digest`)."""
    st = os.stat(path)
    known = _WRITTEN.get((st.st_dev, st.st_ino))
    if remembered and known is not None and known[0] == _identity(path, st):
        return known[1]
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
            size += len(block)
    return {"bytes": size, "sha256": h.hexdigest()}


def manifest(folder: Path, remembered: bool = True) -> dict:
    """Size and SHA-256 of every file of a folder (the manifest itself excluded), marked as ours;
    without ``remembered`` every file is read (see :func:`_digest`)."""
    return {"written_by": "vrbopt",
            "files": {p.name: _digest(p, remembered) for p in sorted(folder.iterdir())
                      if p.name != MANIFEST and p.is_file()}}


def verify_folder(folder: str | Path) -> list[str]:
    """Problems of a published folder against its manifest (empty: complete and intact)."""
    folder = Path(folder)
    try:
        listed = json.loads((folder / MANIFEST).read_text())["files"]
    except (OSError, ValueError, KeyError) as exc:
        return [f"{folder}: no readable manifest ({exc})"]
    actual = manifest(folder, remembered=False)["files"]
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


_SYNC_FILE_RANGE_WRITE = 2  # linux/fs.h


@lru_cache(maxsize=1)
def _sync_file_range():
    """Linux's sync_file_range(2) from the C library, or None where there is none."""
    try:
        function = ctypes.CDLL(None, use_errno=True).sync_file_range
    except (AttributeError, OSError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_int64, ctypes.c_int64, ctypes.c_uint]
    return function


def start_writeback(fd: int, offset: int, length: int) -> bool:
    """Start writing a range of a file to the disk now, without waiting for it (Linux's
    ``sync_file_range(SYNC_FILE_RANGE_WRITE)``; nothing elsewhere); whether the system took it.
    A big table's parts are handed to the disk as they are written, so the fsync that publishes
    the folder waits only for the last ones instead of for gigabytes at the end. A hint: the
    fsync still reports any write error, so a refusal here is left to it."""
    function = _sync_file_range()
    return function is not None and function(fd, offset, length, _SYNC_FILE_RANGE_WRITE) == 0


#: Direct I/O's unit: offsets, lengths and buffer addresses of direct reads and writes are
#: multiples of it (the page size, a multiple of a disk's logical block).
DIRECT_ALIGN = mmap.PAGESIZE


def takes_direct_io(path: str | Path) -> bool:
    """Whether the (empty) file ``path`` takes direct writes and reads (Linux's O_DIRECT: the
    page cache bypassed), tried with one page at its start and truncated again; False where the
    system or the file system has none (tmpfs before Linux 6.6, most network file systems)."""
    if not hasattr(os, "O_DIRECT"):
        return False
    page = mmap.mmap(-1, DIRECT_ALIGN)  # page-aligned, zeros
    try:
        fd = os.open(path, os.O_RDWR | os.O_DIRECT)
        try:
            written = os.pwrite(fd, page, 0)
            read = os.preadv(fd, [page], 0)
            os.ftruncate(fd, 0)
        finally:
            os.close(fd)
    except OSError:
        return False
    finally:
        page.close()
    return written == read == DIRECT_ALIGN


_staging: mmap.mmap | None = None


def aligned_buffer(size: int) -> mmap.mmap:
    """A page-aligned buffer of at least ``size`` bytes for direct I/O, this process's one
    (grown when a bigger one is asked for, reused otherwise: a table's parts are of a size)."""
    global _staging
    if _staging is None or len(_staging) < size:
        if _staging is not None:
            _staging.close()
        _staging = mmap.mmap(-1, max(DIRECT_ALIGN, -(-size // DIRECT_ALIGN) * DIRECT_ALIGN))
    return _staging


def pwrite_all(fd: int, data, offset: int) -> int:
    """Write all of ``data`` (a buffer) at ``offset`` of ``fd``; returns where it ends."""
    view = memoryview(data).cast("B")
    while view:
        n = os.pwrite(fd, view, offset)
        offset += n
        view = view[n:]
    return offset


def fsync_path(path: Path) -> None:
    """fsync a file or a folder by its path (opened read-only: a folder cannot be opened to write)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


#: The marker file inside a staging area: names the target, locked by the run that owns it.
STAGING_MARK = ".vrbopt-staging"
_TOKEN_HEX = 12


def _staging_pattern(name: str) -> re.Pattern:
    return re.compile(re.escape(f".{name}.vrbopt-") + f"[0-9a-f]{{{_TOKEN_HEX}}}")


def _read_mark(area: Path, name: str) -> tuple[int, dict | None]:
    """(fd, marker) of a staging area's marker (fd -1: none; marker None: not ours for ``name``)."""
    try:
        fd = os.open(area / STAGING_MARK, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return -1, None
    try:
        data = json.loads(os.read(fd, 4096).decode())
        ok = isinstance(data, dict) and data.get("vrbopt") == "staging" and data.get("target") == name
        return fd, data if ok else None
    except (ValueError, UnicodeDecodeError, OSError):
        return fd, None


def _sweep(parent: Path, name: str, mine: Path) -> list[dict]:
    """Remove the dead staging areas of target ``name`` in ``parent`` (proved ours: exact name,
    a real folder, our marker naming this target, its lock free); return the markers of the live
    ones (another run writing the same target)."""
    pattern, live = _staging_pattern(name), []
    for e in os.scandir(parent):
        if not pattern.fullmatch(e.name) or e.path == str(mine) or not e.is_dir(follow_symlinks=False):
            continue
        fd, mark = _read_mark(Path(e.path), name)
        if fd < 0:
            continue  # no marker: not proved ours (a run between creating it and marking it)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                live.append(mark or {})  # a live run (its marker may still be being written)
                continue
            if mark is not None:
                shutil.rmtree(e.path, ignore_errors=True)
        finally:
            os.close(fd)
    return live


class OutputFolder:
    """A result folder built aside and published whole (see the module docstring).

    Use as ``with OutputFolder(path) as out: write_atomic(out.path / "a.csv", text)``; the folder
    is published when the block ends normally and discarded when it raises. ``target`` is the
    resolved path :func:`check_output_path` returns; ``force`` replaces a folder that holds files
    vrbopt did not write.
    """

    def __init__(self, target: Path, force: bool = False):
        self.target = Path(target)
        self.force = force
        self._area: Path | None = None
        self._mark_fd = -1

    @property
    def path(self) -> Path:
        """The folder to write the new result's files into."""
        if self._area is None:
            raise RuntimeError("OutputFolder.path is only valid inside the with block")
        return self._area / "result"

    def __enter__(self) -> OutputFolder:
        parent, name = self.target.parent, self.target.name
        try:
            parent.mkdir(parents=True, exist_ok=True)
            area = parent / f".{name}.vrbopt-{secrets.token_hex(_TOKEN_HEX // 2)}"
            area.mkdir(mode=0o700)
        except OSError as exc:
            raise UsageError(f"--out: {self.target}: cannot write there ({exc.strerror})") from None
        self._area = area
        try:
            self._mark_fd = os.open(area / STAGING_MARK, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
            fcntl.flock(self._mark_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            mark = {"vrbopt": "staging", "target": name, "pid": os.getpid(), "started_ns": time.time_ns(),
                    "token": area.name[-_TOKEN_HEX:]}
            os.write(self._mark_fd, json.dumps(mark).encode())
            os.fsync(self._mark_fd)
            (area / "result").mkdir()
            os.chmod(area / "result", 0o777 & ~_UMASK)
            older = [m for m in _sweep(parent, name, area)
                     if (m.get("started_ns", 0), m.get("token", "")) <= (mark["started_ns"], mark["token"])]
            if older:
                raise UsageError(f"--out: {self.target}: another vrbopt run is writing this folder")
        except BaseException:
            self._discard()
            raise
        return self

    def __exit__(self, kind, value, traceback) -> None:
        try:
            if kind is None:
                self._publish()
        finally:
            self._discard()

    def _discard(self) -> None:
        """Remove the staging area (the new files, or the previous result after publishing) and
        release the lock: the marker goes last, so a kill midway leaves an area still proved ours."""
        if self._area is not None:
            for entry in os.scandir(self._area):
                if entry.name != STAGING_MARK:
                    if entry.is_dir(follow_symlinks=False):
                        shutil.rmtree(entry.path, ignore_errors=True)
                    else:
                        os.unlink(entry.path)
            shutil.rmtree(self._area, ignore_errors=True)
            self._area = None
        if self._mark_fd >= 0:
            os.close(self._mark_fd)
            self._mark_fd = -1

    def _publish(self) -> None:
        result = self.path
        write_atomic(result / MANIFEST, json.dumps(manifest(result), indent=2) + "\n")
        for p in result.iterdir():
            with open(p, "rb") as f:
                os.fsync(f.fileno())
        fsync_path(result)
        if not self.force:  # again: files may have been added while the show was solved
            refuse_foreign("--out", self.target, self.target)
        if not self.target.exists():
            os.rename(result, self.target)
        elif not _exchange(result, self.target):
            # no atomic exchange here: move the old result into the staging area first (a short
            # window without it)
            assert self._area is not None
            os.rename(self.target, self._area / "previous")
            os.rename(result, self.target)
        fsync_path(self.target.parent)
