"""Output files and folders that are checked before the work and written atomically.

A command that computes for minutes must not fail at the end because its output path cannot
be written, and a failed run must leave the previous outputs as they were. So:

- :func:`check_output_file` is called before the work: the folder exists, is a folder and
  accepts a new file (tried for real, so it also holds for root and read-only mounts), and the
  path is not a folder;
- :func:`atomic_write` (and :func:`atomic_write_text`, :func:`atomic_write_json`) write a
  temporary file in the same folder and rename it over the target when it is complete;
- :func:`replace_dir` builds a whole folder beside the target and swaps it in at the end.

Errors are :class:`~t2r_plugin.errors.InvalidInputError` naming the path (one line at the
command line). Light: the standard library only.
"""

from __future__ import annotations

import contextlib
import json
import os
import os.path as osp
import shutil
import tempfile
from typing import Any, BinaryIO, Callable, Iterator, Sequence, Union

from t2r_plugin.errors import InvalidInputError

PathLike = Union[str, os.PathLike]


def describe_os_error(err: OSError) -> str:
    """One line for an ``OSError``: ``path: reason`` (both paths for a failed rename)."""
    reason = err.strerror or str(err) or type(err).__name__
    if err.filename is not None and err.filename2 is not None:
        return f'{err.filename} -> {err.filename2}: {reason}'
    if err.filename is not None:
        return f'{err.filename}: {reason}'
    return f'{reason} ({type(err).__name__})' if err.strerror else str(err) or type(err).__name__


def check_output_file(path: PathLike, what: str = 'output file') -> str:
    """Check, before any work, that ``path`` can be written; returns it as a string.

    Args:
        path: The file to be written.
        what: What it is (``'--json file'``), for the message.

    Raises:
        InvalidInputError: The path is a folder, its folder does not exist or is a file,
            or no file can be created there (read-only, no permission).
    """
    path = os.fspath(path)
    if not str(path).strip():
        raise InvalidInputError(f'{what}: empty path')
    if osp.isdir(path):
        raise InvalidInputError(f'{path}: {what} is a folder')
    folder = osp.dirname(osp.abspath(path))
    if not osp.exists(folder):
        raise InvalidInputError(f'{path}: cannot write the {what}: folder {folder} does not exist')
    if not osp.isdir(folder):
        raise InvalidInputError(f'{path}: cannot write the {what}: {folder} is not a folder')
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix='.t2r-write-check-'):
            pass
    except OSError as err:
        raise InvalidInputError(
            f'{path}: cannot write the {what} ({err.strerror or err})'
        ) from None
    return str(path)


def current_umask() -> int:
    """The process's file mode creation mask (read without changing it where Linux allows)."""
    try:
        with open('/proc/self/status', encoding='ascii') as f:
            for line in f:
                if line.startswith('Umask:'):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere: the classic read-and-restore
    os.umask(mask)
    return mask


def replacement_mode(path: str, default: int) -> int:
    """The mode a replacement of ``path`` gets: the old file's, or ``default`` less the umask.

    ``tempfile`` creates its files 0600 and folders 0700 (private by design); an output that
    replaces a file or appears anew should look as if ``open()`` / ``mkdir()`` had made it.
    """
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        return default & ~current_umask()


def atomic_write(path: PathLike, write: Callable[[BinaryIO], Any]) -> None:
    """Write a file atomically: ``write(f)`` fills a temporary file that replaces ``path``.

    The temporary file lives in the same folder (a rename there is atomic); on any error it is
    removed and ``path`` keeps its previous content. The new file keeps the mode of the one it
    replaces, or gets the usual ``0666`` less the umask.
    """
    path = os.fspath(path)
    folder = osp.dirname(osp.abspath(path))
    base = osp.basename(path)
    stem, ext = osp.splitext(base)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f'.{stem}.', suffix=f'.tmp{ext}')
    try:
        with os.fdopen(fd, 'wb') as f:
            write(f)
        os.chmod(tmp, replacement_mode(path, 0o666))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def atomic_write_text(path: PathLike, text: str) -> None:
    """Write UTF-8 text atomically (see :func:`atomic_write`)."""
    atomic_write(path, lambda f: f.write(text.encode('utf-8')))


def atomic_write_json(path: PathLike, obj: Any, indent: int = 2) -> None:
    """Write ``obj`` as JSON atomically (as ``json.dump`` writes it)."""
    text = json.dumps(obj, indent=indent) + '\n'
    atomic_write_text(path, text)


def temporary_sibling(path: PathLike, what: str) -> str:
    """A new empty folder next to ``path`` (same file system, so a rename can swap them)."""
    path = osp.abspath(os.fspath(path))
    try:
        return tempfile.mkdtemp(dir=osp.dirname(path), prefix=f'.{osp.basename(path)}.{what}-')
    except OSError as err:
        raise InvalidInputError(
            f'{path}: cannot write in {osp.dirname(path)} ({err.strerror or err})'
        ) from None


@contextlib.contextmanager
def replace_dir(target: PathLike) -> Iterator[str]:
    """Build a folder elsewhere and swap it in for ``target`` as a whole.

    Yields a temporary folder beside ``target``. When the block ends without error the old
    ``target`` (if any) is moved aside, the new folder renamed to ``target``, and the old one
    deleted; on error the temporary folder is deleted and ``target`` is untouched.
    """
    target = osp.abspath(os.fspath(target))
    tmp = temporary_sibling(target, 'new')
    try:
        yield tmp
        os.chmod(tmp, replacement_mode(target, 0o777))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if osp.lexists(target):
        old = temporary_sibling(target, 'old')
        os.rmdir(old)  # a free name on the same file system
        os.rename(target, old)
    try:
        os.rename(tmp, target)
    except BaseException:
        if old is not None:
            os.rename(old, target)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def check_replaceable_dir(
    path: PathLike, overwrite: bool, markers: Sequence[str], what: str = 'output folder'
) -> str:
    """Check, before any work, that a whole folder may be (re)written at ``path``.

    A missing or empty folder is fine. A non-empty one is refused unless ``overwrite``, and
    even then only when it holds one of ``markers`` (it looks like an earlier output of the
    same kind): ``--overwrite`` must never replace, say, a home folder given by mistake.

    Args:
        path: The folder.
        overwrite: Whether an existing output may be replaced (as a whole).
        markers: Entry names one of which an earlier output has.
        what: What is written, for the messages.

    Returns:
        The absolute path; its parent folder exists afterwards.

    Raises:
        InvalidInputError: A file at ``path``, a non-empty folder without ``overwrite``, or
            with ``overwrite`` a folder that holds none of ``markers``.
    """
    if not str(os.fspath(path)).strip():
        raise InvalidInputError(f'empty path given for the {what}')
    path = osp.abspath(os.fspath(path))
    if osp.lexists(path) and not osp.isdir(path):
        raise InvalidInputError(f'{path}: exists and is not a folder; cannot write the {what}')
    entries = os.listdir(path) if osp.isdir(path) else []
    if entries and not overwrite:
        raise InvalidInputError(
            f'{path}: folder is not empty ({len(entries)} entries); pass --overwrite to replace '
            f'it as a whole, or choose a new folder'
        )
    if entries and not set(entries) & set(markers):
        raise InvalidInputError(
            f'{path}: --overwrite replaces a {what} only, and this folder holds none of '
            f'{", ".join(markers)}; remove it yourself if it is meant to go'
        )
    os.makedirs(osp.dirname(path), exist_ok=True)
    return path


def replace_prefix(obj: Any, old: str, new: str) -> Any:
    """``obj`` with every string that starts with folder ``old`` moved to ``new`` (recursive)."""
    if isinstance(obj, str):
        if obj == old or obj.startswith(old.rstrip(os.sep) + os.sep):
            return new + obj[len(old) :]
        return obj
    if isinstance(obj, dict):
        return {k: replace_prefix(v, old, new) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(replace_prefix(v, old, new) for v in obj)
    return obj
