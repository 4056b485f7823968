"""Writing files without following symlinks, and checking output folders before use.

Plan caches and run folders may be shared: whoever can write into one could plant a symlink
at a path forte_torch is about to write (``entry.raw.txt -> ~/.bashrc``), and a plain
``open(path, "w")`` would write through it. Every file forte_torch writes into a cache or a
run folder goes through this module instead:

* :func:`write_new_text` creates a file that must not exist yet (``O_CREAT | O_EXCL |
  O_NOFOLLOW``): an existing file raises :class:`FileExistsError`, a symlink (dangling or
  not) :class:`UnsafePathError`.
* :func:`write_text_nofollow` / :func:`write_bytes_nofollow` (re)write a file atomically: a
  fresh temp file beside it (created exclusively, never through a link), then a rename over
  the target. A symlink at the target is refused.
* :func:`open_text_nofollow` opens a fresh file for streaming (the step log).
* :func:`replaced_via_private_dir` gives a third-party writer (ffmpeg, parquet) a path in a
  private folder and renames the result into place.
* :func:`check_output_dir` / :func:`make_output_dir` turn every output-folder problem (a
  file in the way, a symlink, a folder that cannot be written) into one-line
  :class:`~forte_torch.exceptions.ConfigError`.

Every file forte_torch *reads* (configs, plan files, plan-cache entries, plan-memory
records, run folders' summaries, configs and step logs, images) goes through the readers
here, :func:`read_bytes`, :func:`read_text`, :func:`read_json` and :func:`open_regular`:

* only a regular file is read: it is opened with ``O_NOFOLLOW | O_NONBLOCK``, so a symlink
  in the last component (dangling, looping or not) is refused, and a FIFO, a device, a
  socket or a folder is refused without ever blocking on it;
* a file of more bytes than its kind's limit (:data:`LIMITS`) is refused before it is read,
  and one that grows past it while read is refused too;
* with ``root`` (the folder the caller was pointed at: a plan cache, a sweep folder), a link
  in a folder between ``root`` and the file that leads out of ``root`` is refused;
* JSON is read with a nesting limit and, by default, without ``NaN`` or infinities
  (``1e999`` included);
* every problem is one :class:`UnreadableFileError` line: which file, what is wrong with it,
  and what is accepted.

:func:`list_files` lists the candidates of a folder (``*.json``) without opening or
following any of them; whoever reads them gets the one-line error of the file at fault.

Only the last component of a path is checked for being a symlink when it is written or
named on its own: the folders above it (``/tmp`` on some systems) may be links. Below a
``root`` a link may point anywhere inside that root, never out of it.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import shutil
import stat
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from forte_torch.exceptions import ConfigError

__all__ = [
    "JSON_MAX_DEPTH",
    "LIMITS",
    "UnreadableFileError",
    "UnsafePathError",
    "check_inside",
    "check_output_dir",
    "check_path_component",
    "check_target",
    "list_files",
    "loads_json",
    "make_output_dir",
    "nesting_depth",
    "open_regular",
    "open_text_nofollow",
    "read_bytes",
    "read_json",
    "read_text",
    "refuse_symlink",
    "replaced_via_private_dir",
    "write_bytes_nofollow",
    "write_new_text",
    "write_text_nofollow",
]

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_ACCEPTED = "give a folder that exists or can be created, and that you can write"
_NEW = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC | getattr(os, "O_BINARY", 0)


class UnsafePathError(ConfigError):
    """A path forte_torch was about to write is a symlink (or otherwise not a plain file or
    folder of its own); nothing was written through it."""


def _symlink_refused(path: Path, what: str) -> UnsafePathError:
    target = os.readlink(path) if os.path.islink(path) else "?"
    return UnsafePathError(
        f"refusing to write {what} {str(path)!r}: it is a symlink (to {target!r}); forte_torch "
        "writes only plain files it creates itself: remove the link or use another folder")


def refuse_symlink(path: str | Path, what: str = "file") -> None:
    """Raise :class:`UnsafePathError` when ``path`` itself is a symlink (dangling or not)."""
    if os.path.islink(path):
        raise _symlink_refused(Path(path), what)


def check_target(path: Path, what: str) -> None:
    """Refuse to (re)write ``path`` when it is a symlink or exists as anything but a regular
    file (a FIFO, a device, a socket, a folder): :class:`UnsafePathError`, one line."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise UnsafePathError(f"refusing to write {what} {str(path)!r}: {exc.strerror or exc}; "
                              "give a path in a folder you can read and write") from None
    if stat.S_ISLNK(st.st_mode):
        raise _symlink_refused(path, what)
    kind = _kind_of(st.st_mode)
    if kind is not None:
        raise UnsafePathError(f"refusing to write {what} {str(path)!r}: it is {kind}, not a regular "
                              "file; forte_torch writes only plain files: remove it or use another path")


def _create(path: Path, what: str) -> int:
    """A descriptor of a new file at ``path``; never follows or replaces anything."""
    try:
        return os.open(path, _NEW, 0o666)
    except FileExistsError:
        if os.path.islink(path):
            raise _symlink_refused(path, what) from None
        raise
    except OSError as exc:  # ELOOP where O_EXCL did not catch the link first
        if os.path.islink(path):
            raise _symlink_refused(path, what) from None
        raise ConfigError(f"cannot write {what} {str(path)!r}: {exc.strerror or exc}; "
                          f"{_ACCEPTED}") from None


def write_new_text(path: str | Path, text: str, *, what: str = "file") -> Path:
    """Write ``text`` (UTF-8) to a file that must not exist yet.

    Raises:
        UnsafePathError: ``path`` is a symlink.
        FileExistsError: ``path`` exists (it is left as it is).
    """
    path = Path(path)
    fd = _create(path, what)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(text.encode("utf-8"))
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return path


def write_bytes_nofollow(path: str | Path, data: bytes, *, what: str = "file") -> Path:
    """(Re)write ``path`` with ``data`` atomically, never through a symlink.

    The data goes to a new temp file beside ``path`` (random name, created exclusively),
    which is then renamed over ``path``; a rename replaces a name, it never writes into what
    a link points to. A symlink at ``path``, or anything there but a regular file (a FIFO,
    a device, a folder), is refused with :class:`UnsafePathError`.
    """
    path = Path(path)
    check_target(path, what)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    fd = _create(tmp, what)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_text_nofollow(path: str | Path, text: str, *, what: str = "file") -> Path:
    """:func:`write_bytes_nofollow` of ``text`` encoded as UTF-8."""
    return write_bytes_nofollow(path, text.encode("utf-8"), what=what)


def open_text_nofollow(path: str | Path, *, what: str = "file") -> IO[str]:
    """A fresh text file (UTF-8) at ``path`` for streaming writes.

    An existing plain file is removed first (so a hard link planted there is not written
    through either); a symlink is refused with :class:`UnsafePathError`.
    """
    path = Path(path)
    check_target(path, what)
    path.unlink(missing_ok=True)
    return os.fdopen(_create(path, what), "w", encoding="utf-8")


@contextlib.contextmanager
def replaced_via_private_dir(path: str | Path, *, what: str = "file") -> Iterator[Path]:
    """A path (same file name) inside a new private folder next to ``path``; when the block
    ends without an error, the file written there is renamed onto ``path``.

    For writers that take a path and open it themselves (ffmpeg, parquet): nobody else can
    plant anything in a folder made by :func:`tempfile.mkdtemp`. A symlink at ``path`` is
    refused with :class:`UnsafePathError`.
    """
    path = Path(path)
    check_target(path, what)
    private = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        tmp = private / path.name
        yield tmp
        if tmp.is_file() and not tmp.is_symlink():
            os.replace(tmp, path)
    finally:
        shutil.rmtree(private, ignore_errors=True)


def check_path_component(name: str, what: str = "folder name") -> str:
    """``name`` when it is one path component that stays inside its parent (not empty, not
    ``.`` or ``..``, no ``/``, ``\\`` or NUL); else a one-line :class:`ConfigError`."""
    if (not isinstance(name, str) or name in ("", ".", "..")
            or any(c in name for c in ("/", "\\", "\0"))):
        raise ConfigError(f"{what} {name!r} is not accepted: it must be one folder name (not "
                          "empty, not '.' or '..', no '/', '\\' or NUL character)")
    return name


def check_output_dir(path: str | Path, what: str = "output folder", *,
                     use: str = "an output folder") -> Path:
    """Check that ``path`` is, or can be made, a folder forte_torch may write into.

    Raises a one-line :class:`ConfigError` (``"<what> '<path>' cannot be used as <use>:
    <why>; <what is accepted>"``) when ``path`` is a file or a symlink, when a folder above
    it is a file, or when the nearest existing folder is not writable. Creates nothing.
    """
    path = Path(path)
    head = f"{what} {str(path)!r} cannot be used as {use}"
    if os.path.islink(path):
        raise UnsafePathError(
            f"{head}: it is a symlink (to {os.readlink(path)!r}); forte_torch writes only into "
            "real folders, never through links: give the folder itself")
    if path.exists():
        if not path.is_dir():
            raise ConfigError(f"{head}: it is a file, not a folder; {_ACCEPTED}")
        existing = path
    else:
        existing = path.parent
        while not os.path.lexists(existing) and existing != existing.parent:
            existing = existing.parent
        if not existing.is_dir():
            kind = "a file" if existing.exists() else "a broken symlink"
            raise ConfigError(f"{head}: {str(existing)!r} above it is {kind}, not a folder; "
                              f"{_ACCEPTED}")
    if not os.access(existing, os.W_OK | os.X_OK):
        where = "it" if existing == path else f"{str(existing)!r} above it"
        raise ConfigError(f"{head}: {where} is not writable by this user; {_ACCEPTED}")
    return path


def make_output_dir(path: str | Path, what: str = "output folder", *,
                    use: str = "an output folder") -> Path:
    """:func:`check_output_dir`, then create the folder (and its parents)."""
    path = check_output_dir(path, what, use=use)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{what} {str(path)!r} cannot be used as {use}: "
                          f"{exc.strerror or exc}; {_ACCEPTED}") from None
    return path


# --------------------------------------------------------------------------- reading

#: Largest file [bytes] each kind of input may be; a bigger one is refused unread.
LIMITS: Mapping[str, int] = {
    "config": 1 << 20,          # an episode or sweep config: a few kB
    "plan": 1 << 20,            # a plan file, a raw model text
    "cache entry": 4 << 20,     # a plan-cache entry (its prompt text is the largest part)
    "memory record": 1 << 20,   # a plan-memory record
    "summary": 4 << 20,         # a run's summary.json
    "step log": 1 << 30,        # a run's steps.jsonl (a 200-step log: about 0.5 MB)
    "image": 64 << 20,          # an image a vision planner reads
    "model file": 64 << 20,     # a model folder's config.json, an MJCF file
}
#: Deepest nesting of objects and arrays accepted in JSON input.
JSON_MAX_DEPTH = 32

_READ = os.O_RDONLY | _NOFOLLOW | getattr(os, "O_NONBLOCK", 0) | _CLOEXEC | getattr(os, "O_BINARY", 0)
_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


class UnreadableFileError(ConfigError):
    """A file forte_torch was asked to read is not a regular file it may read (a symlink, a
    FIFO, a device, a folder, too big, unreadable, not UTF-8, not the JSON it must be); the
    one-line message names the file, what is wrong and what is accepted. Nothing blocked on
    it and nothing was followed through it."""


def _size(n: int) -> str:
    return f"{n / (1 << 20):g} MiB" if n >= 1 << 20 else f"{n} bytes"


def _unreadable(path: Path, what: str, why: str, limit: int | None = None) -> UnreadableFileError:
    accepted = "a regular file (not a symlink, FIFO, device or folder)"
    if limit is not None:
        accepted += f" of at most {_size(limit)}"
    return UnreadableFileError(f"{what} {str(path)!r} cannot be read: {why}; forte_torch reads "
                               f"only {accepted}")


def _link_note(path: Path) -> str:
    try:
        return f"it is a symlink (to {os.readlink(path)!r})"
    except OSError:
        return "it is a symlink"


def _kind_of(mode: int) -> str | None:
    """What a non-regular file is (None: a regular file)."""
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def check_inside(path: str | Path, root: str | Path, *, what: str = "file") -> Path:
    """``path`` when the folder holding it, with every link resolved, lies inside ``root``
    (itself resolved: a root that is a link is the folder it names); else a one-line
    :class:`UnsafePathError`. The last component is not resolved (the readers and
    writers refuse a link there themselves)."""
    path = Path(path)
    real_root = Path(os.path.realpath(root))
    parent = Path(os.path.realpath(path.parent))
    if parent != real_root and real_root not in parent.parents:
        raise UnsafePathError(
            f"{what} {str(path)!r} is refused: a folder on its path is a symlink that leads out of "
            f"{str(root)!r} (to {str(parent)!r}); forte_torch follows links only inside the folder "
            "it was given")
    return path


@contextlib.contextmanager
def open_regular(path: str | Path, *, what: str, limit: int,
                 root: str | Path | None = None) -> Iterator[IO[bytes]]:
    """A binary file object of the regular file ``path``, opened without following a link
    in its last component and without blocking (see the module docstring); its size is at
    most ``limit`` bytes when opened. ``root``: a link above the file may not lead out of it.

    Raises:
        UnreadableFileError: anything but a readable regular file of at most ``limit`` bytes.
    """
    path = Path(path)
    if root is not None:
        check_inside(path, root, what=what)
    try:
        fd = os.open(path, _READ)
    except FileNotFoundError:
        why = (f"{_link_note(path)} that points nowhere" if os.path.islink(path)
               else "it does not exist")
        raise _unreadable(path, what, why, limit) from None
    except PermissionError:
        raise _unreadable(path, what, "permission denied", limit) from None
    except OSError as exc:  # ELOOP: the last component is a link (O_NOFOLLOW)
        why = _link_note(path) if os.path.islink(path) else (exc.strerror or str(exc))
        raise _unreadable(path, what, why, limit) from None
    try:
        st = os.fstat(fd)
        kind = _kind_of(st.st_mode)
        if kind is not None:
            raise _unreadable(path, what, f"it is {kind}", limit)
        if st.st_size > limit:
            raise _unreadable(path, what, f"it holds {st.st_size} bytes, more than the "
                              f"{_size(limit)} accepted for a {what}", limit)
        fh = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with fh:
        yield fh


def read_bytes(path: str | Path, *, what: str, limit: int, root: str | Path | None = None) -> bytes:
    """The content of the regular file ``path`` (:func:`open_regular`); a file that grows
    past ``limit`` while read is refused too."""
    with open_regular(path, what=what, limit=limit, root=root) as fh:
        try:
            data = fh.read(limit + 1)
        except OSError as exc:
            raise _unreadable(Path(path), what, exc.strerror or str(exc), limit) from None
    if len(data) > limit:
        raise _unreadable(Path(path), what, f"it grew past the {_size(limit)} accepted for a "
                          f"{what} while it was read", limit)
    return data


def read_text(path: str | Path, *, what: str, limit: int, root: str | Path | None = None) -> str:
    """:func:`read_bytes` decoded as UTF-8 (anything else is a one-line error)."""
    data = read_bytes(path, what=what, limit=limit, root=root)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UnreadableFileError(f"{what} {str(path)!r} is not UTF-8 text (byte {exc.start} is "
                                  f"{data[exc.start:exc.start + 1]!r}); it must be UTF-8 JSON or text") from None


def nesting_depth(obj: Any) -> int:
    """Levels of nested mappings and lists/tuples in ``obj`` (a scalar: 0), found without
    recursion (and without walking past :data:`JSON_MAX_DEPTH` + 1 levels)."""
    deepest, stack = 0, [(obj, 1)]
    while stack:
        node, level = stack.pop()
        if isinstance(node, Mapping):
            children: Any = node.values()
        elif isinstance(node, list | tuple):
            children = node
        else:
            continue
        deepest = max(deepest, level)
        if level > JSON_MAX_DEPTH:  # deep enough to refuse; no need to walk the rest
            break
        stack.extend((child, level + 1) for child in children)
    return deepest


def _first_nonfinite(data: Any) -> str | None:
    """The dotted path of the first NaN or infinity in parsed JSON (None: there is none)."""
    stack: list[tuple[Any, str]] = [(data, "")]
    while stack:
        node, where = stack.pop()
        if isinstance(node, float) and not math.isfinite(node):
            return where or "the value"
        if isinstance(node, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k)) for k, v in reversed(node.items()))
        elif isinstance(node, list):
            stack.extend((v, f"{where}[{i}]") for i, v in reversed(list(enumerate(node))))
    return None


def loads_json(text: str, *, what: str, finite: bool = True) -> Any:
    """``json.loads(text)`` with the nesting limit (:data:`JSON_MAX_DEPTH`) and, with
    ``finite`` (the default), no ``NaN``, ``Infinity`` or number that overflows to one (the
    error names the field); every problem is one :class:`UnreadableFileError` line starting
    with ``what``."""
    try:
        data = json.loads(text)
    except RecursionError:
        deep = True
    except ValueError as exc:  # JSONDecodeError, or an integer of too many digits
        raise UnreadableFileError(f"{what} is not valid JSON ({exc})") from None
    else:
        deep = nesting_depth(data) > JSON_MAX_DEPTH
    if deep:
        raise UnreadableFileError(f"{what} is nested deeper than {JSON_MAX_DEPTH} levels of objects "
                                  f"or arrays (at most {JSON_MAX_DEPTH} are accepted)")
    if finite:
        where = _first_nonfinite(data)
        if where is not None:
            raise UnreadableFileError(f"{what}: {where} is not a finite number (NaN or an infinity); "
                                      "every number must be finite")
    return data


def read_json(path: str | Path, *, what: str, limit: int, root: str | Path | None = None,
              finite: bool = True, expect: type | tuple[type, ...] | None = dict) -> Any:
    """The JSON value of the regular file ``path`` (:func:`read_text`, :func:`loads_json`).
    ``expect``: the type the top-level value must have (default a JSON object; None: any)."""
    text = read_text(path, what=what, limit=limit, root=root)
    data = loads_json(text, what=f"{what} {str(path)!r}", finite=finite)
    if expect is not None and not isinstance(data, expect):
        want = "a JSON object" if expect is dict else " or ".join(
            t.__name__ for t in (expect if isinstance(expect, tuple) else (expect,)))
        raise UnreadableFileError(f"{what} {str(path)!r} must hold {want}, not "
                                  f"{_json_kind(data)}")
    return data


def _json_kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    return "a JSON object" if isinstance(value, dict) else type(value).__name__


def list_files(directory: str | Path, suffix: str) -> list[Path]:
    """The entries of ``directory`` whose names end in ``suffix`` (sorted by name), whatever
    they are: nothing is opened, stat-ed through a link or followed. A reader of each gets
    the one-line error of an entry that is not a readable regular file. An unreadable folder
    is one :class:`UnreadableFileError`."""
    directory = Path(directory)
    try:
        names = sorted(e.name for e in os.scandir(directory) if e.name.endswith(suffix))
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise UnreadableFileError(f"folder {str(directory)!r} cannot be listed: "
                                  f"{exc.strerror or exc}; give a folder you can read") from None
    return [directory / n for n in names]
