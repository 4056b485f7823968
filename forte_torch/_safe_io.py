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

Only the last component of a path is checked for being a symlink: the folders above it
(``/tmp`` on some systems) may be links.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from forte_torch.exceptions import ConfigError

__all__ = [
    "UnsafePathError",
    "check_output_dir",
    "check_path_component",
    "make_output_dir",
    "open_text_nofollow",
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


def _create(path: Path, what: str) -> int:
    """A descriptor of a new file at ``path``; never follows or replaces anything."""
    try:
        return os.open(path, _NEW, 0o666)
    except FileExistsError:
        if os.path.islink(path):
            raise _symlink_refused(path, what) from None
        raise
    except OSError:  # ELOOP where O_EXCL did not catch the link first
        if os.path.islink(path):
            raise _symlink_refused(path, what) from None
        raise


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
    a link points to. A symlink at ``path`` is refused with :class:`UnsafePathError`.
    """
    path = Path(path)
    refuse_symlink(path, what)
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
    refuse_symlink(path, what)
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
    refuse_symlink(path, what)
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
