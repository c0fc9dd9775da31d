"""Output files and folders that are checked before the work and written atomically.

A command that computes for minutes must not fail at the end because its output path cannot
be written, and a failed run must leave the previous outputs as they were. So:

- :func:`check_output_file` is called before the work: the folder exists, is a folder and
  accepts a new file (tried for real, so it also holds for root and read-only mounts), and the
  path is not a folder;
- :func:`atomic_write` (and :func:`atomic_write_text`, :func:`atomic_write_json`) write a
  temporary file in the same folder and rename it over the target when it is complete;
- :func:`replace_dir` builds a whole folder beside the target and swaps it in at the end;
- :func:`output_group` makes several outputs all-or-nothing: inside it, every
  :func:`atomic_write` (and :func:`commit_files`) only stages its file, and when the block ends
  all staged files are renamed in together (with the signals that stop a run held back), or,
  when one rename fails, the ones already renamed are rolled back;
- temporary names hold ``.t2r-<pid>-`` (:func:`temporary_name`): a run removes the ones an
  interrupted run (a process that no longer exists) left beside its targets
  (:func:`remove_leftovers`).

Errors are :class:`~t2r_plugin.errors.InvalidInputError` naming the path (one line at the
command line). Light: the standard library only.
"""

from __future__ import annotations

import contextlib
import json
import os
import os.path as osp
import re
import shutil
import tempfile
import uuid
from typing import Any, BinaryIO, Callable, Iterator, List, Optional, Sequence, Tuple, Union

from t2r_plugin.errors import InvalidInputError
from t2r_plugin.interruption import raise_if_stopped, signals_held

PathLike = Union[str, os.PathLike]


def describe_os_error(err: OSError, path: Optional[PathLike] = None) -> str:
    """One line for an ``OSError``: ``path: reason`` (both paths for a failed rename).

    The one formatter of OS errors (the command line and the converters use it). An error
    that names no file (``write()`` on a full disk) is given ``path``, the output being
    written, when known.
    """
    reason = err.strerror or str(err) or type(err).__name__
    if err.filename is not None and err.filename2 is not None:
        return f'{err.filename} -> {err.filename2}: {reason}'
    if err.filename is not None:
        return f'{err.filename}: {reason}'
    if path is not None:
        return f'{os.fspath(path)}: {reason}'
    return f'{reason} ({type(err).__name__})' if err.strerror else str(err) or type(err).__name__


@contextlib.contextmanager
def naming_path(path: PathLike) -> Iterator[None]:
    """Give an ``OSError`` raised in the block that names no file ``path`` as its file name.

    ``write()`` on a full disk raises ``ENOSPC`` without a path; the writers wrap their work in
    this so that the command line (:func:`describe_os_error`) says which output failed.
    """
    try:
        yield
    except OSError as err:
        if err.filename is not None:
            raise
        raise OSError(
            err.errno, err.strerror or str(err) or type(err).__name__, os.fspath(path)
        ) from None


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
        probe_writable(folder)
    except OSError as err:
        raise InvalidInputError(
            f'{path}: cannot write the {what} ({err.strerror or err})'
        ) from None
    return str(path)


def probe_writable(folder: PathLike) -> None:
    """Create and delete an empty file in ``folder`` (is it writable?).

    The stopping signals are held meanwhile: an interruption between the two would leave the
    probe behind.

    Raises:
        OSError: No file can be created there.
    """
    with signals_held(), tempfile.NamedTemporaryFile(dir=folder, prefix='.t2r-write-check-'):
        pass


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


# --------------------------------------------------------------------------------------------
# temporary names, leftovers of interrupted runs, signals


def temporary_name(path: PathLike, what: str) -> str:
    """The prefix of a temporary file or folder beside ``path``: ``.<name>.t2r-<pid>-<what>-``.

    The process id tells a later run whether the run that made it still exists
    (:func:`remove_leftovers`).
    """
    return f'.{osp.basename(os.fspath(path))}.t2r-{os.getpid()}-{what}-'


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


def remove_leftovers(path: PathLike) -> List[str]:
    """Remove what an interrupted run left beside ``path``; returns the names removed.

    Recognised: entries named ``.<basename of path>.t2r-<pid>-...`` whose process no longer
    exists. A moved-aside old version (``-old-``) of a ``path`` that is missing is renamed back
    (the run stopped between its two renames); the others are deleted.
    """
    path = osp.abspath(os.fspath(path))
    folder, base = osp.split(path)
    pattern = re.compile(re.escape(f'.{base}.t2r-') + r'(\d+)-(\w+)-')
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        match = pattern.match(name)
        if not match or _alive(int(match.group(1))):
            continue
        full = osp.join(folder, name)
        with contextlib.suppress(OSError):
            if match.group(2) == 'old' and not osp.lexists(path):
                os.rename(full, path)
            elif osp.isdir(full) and not osp.islink(full):
                shutil.rmtree(full)
            else:
                os.remove(full)
            removed.append(name)
    return removed


# --------------------------------------------------------------------------------------------
# several outputs, all or nothing


class _Group:
    """The files staged by an :func:`output_group`: ``(temporary file, target)`` pairs."""

    def __init__(self) -> None:
        self.staged: List[Tuple[str, str]] = []


_GROUPS: List[_Group] = []


@contextlib.contextmanager
def output_group() -> Iterator[_Group]:
    """Make the outputs written in the block all-or-nothing.

    Every :func:`atomic_write` (also ``atomic_write_text`` / ``atomic_write_json``, the
    pictures and pages of the visualizer) inside the block writes its temporary file and
    stages it; when the block ends without error, :func:`commit_files` renames all of them in
    together. On an error (or an interruption) the staged files are deleted and every target
    keeps its previous content. Groups nest: an inner group's files join the outer one.
    """
    group = _Group()
    _GROUPS.append(group)
    try:
        yield group
    except BaseException:
        _GROUPS.remove(group)
        for tmp, _ in group.staged:
            with contextlib.suppress(OSError):
                os.remove(tmp)
        raise
    _GROUPS.remove(group)
    if _GROUPS:
        _GROUPS[-1].staged += group.staged
    else:
        commit_files(group.staged)


def commit_files(staged: Sequence[Tuple[str, str]]) -> None:
    """Rename every ``(temporary file, target)`` in, all or none.

    Each existing target is first moved aside (``.<name>.t2r-<pid>-old-...``), then the new
    file renamed in; if a rename fails, the targets done so far get their old files back and
    the error is raised. The moved-aside files are deleted at the end. The signals that stop a
    run are held back meanwhile (:func:`signals_held`). Inside an :func:`output_group` the
    files are staged for the group instead.
    """
    if _GROUPS:
        _GROUPS[-1].staged += list(staged)
        return
    done: List[Tuple[str, Optional[str]]] = []  # (target, its moved-aside old file)
    with signals_held():
        try:
            raise_if_stopped()  # a stop whose exception was lost: nothing is renamed in
            for tmp, target in staged:
                old = None
                if osp.lexists(target) and not osp.isdir(target):
                    old = osp.join(
                        osp.dirname(osp.abspath(target)),
                        temporary_name(target, 'old') + uuid.uuid4().hex[:8],
                    )
                    os.rename(target, old)
                done.append((target, old))
                os.rename(tmp, target)
        except BaseException:
            for target, old in reversed(done):
                with contextlib.suppress(OSError):
                    if old is not None:
                        os.replace(old, target)
                    elif osp.lexists(target):
                        os.remove(target)
            for tmp, _ in staged:
                with contextlib.suppress(OSError):
                    os.remove(tmp)
            raise
    for _, old in done:
        if old is not None:
            with contextlib.suppress(OSError):
                os.remove(old)


def atomic_write(path: PathLike, write: Callable[[BinaryIO], Any]) -> None:
    """Write a file atomically: ``write(f)`` fills a temporary file that replaces ``path``.

    The temporary file lives in the same folder (a rename there is atomic); on any error or
    interruption it is removed and ``path`` keeps its previous content. The new file keeps the
    mode of the one it replaces, or gets the usual ``0666`` less the umask. Inside an
    :func:`output_group` the rename waits for the group's end. Leftovers of an interrupted
    earlier write of ``path`` are removed first.
    """
    path = os.fspath(path)
    folder = osp.dirname(osp.abspath(path))
    remove_leftovers(path)
    ext = osp.splitext(path)[1]
    tmp = None
    try:
        # held: a signal between creating the file and naming it here would leave it behind
        with signals_held():
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=temporary_name(path, 'tmp'), suffix=ext)
            f = os.fdopen(fd, 'wb')
        with naming_path(path), f:
            write(f)
            f.flush()
            os.fsync(f.fileno())  # a full disk shows here, not after the rename
        os.chmod(tmp, replacement_mode(path, 0o666))
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.remove(tmp)
        raise
    commit_files([(tmp, path)])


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
    remove_leftovers(path)
    try:
        return tempfile.mkdtemp(dir=osp.dirname(path), prefix=temporary_name(path, what))
    except OSError as err:
        raise InvalidInputError(
            f'{path}: cannot write in {osp.dirname(path)} ({err.strerror or err})'
        ) from None


@contextlib.contextmanager
def staging_folder(path: PathLike, what: str) -> Iterator[str]:
    """A new folder beside ``path`` (:func:`temporary_sibling`), deleted if the block fails.

    It is made with the stopping signals held back (:func:`signals_held`), so that no
    interruption can come between making it and knowing its name; on an error or an
    interruption in the block it is deleted with what it holds.
    """
    tmp = None
    try:
        with signals_held():
            tmp = temporary_sibling(path, what)
        yield tmp
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def replace_dir(target: PathLike) -> Iterator[str]:
    """Build a folder elsewhere and swap it in for ``target`` as a whole.

    Yields a temporary folder beside ``target``. When the block ends without error the old
    ``target`` (if any) is moved aside, the new folder renamed to ``target``, and the old one
    deleted (the two renames with the stopping signals held back); on error or interruption
    the temporary folder is deleted and ``target`` is untouched. A ``target`` that is a
    symbolic link to a folder keeps its link: the folder it points to is replaced.
    """
    target = osp.abspath(os.fspath(target))
    if osp.islink(target) and osp.isdir(target):
        target = osp.realpath(target)
    with staging_folder(target, 'new') as tmp:
        with naming_path(target):
            yield tmp
        raise_if_stopped()  # a stop whose exception was lost: the folder is not swapped in
        os.chmod(tmp, replacement_mode(target, 0o777))
    old = None
    try:
        with signals_held():
            if osp.lexists(target):
                old = osp.join(
                    osp.dirname(target), temporary_name(target, 'old') + uuid.uuid4().hex[:8]
                )
                os.rename(target, old)
            try:
                os.rename(tmp, target)
            except BaseException:
                if old is not None:
                    os.rename(old, target)
                    old = None
                raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def check_replaceable_dir(
    path: PathLike,
    overwrite: bool,
    markers: Sequence[str],
    what: str = 'output folder',
    option: str = '--overwrite',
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
        option: What allows replacing it, for the messages.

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
            f'{path}: folder is not empty ({len(entries)} entries); pass {option} to replace '
            f'it as a whole, or choose a new folder'
        )
    if entries and not set(entries) & set(markers):
        raise InvalidInputError(
            f'{path}: {option} replaces a {what} only, and this folder holds none of '
            f'{", ".join(markers)}; remove it yourself if it is meant to go, or choose a new '
            f'folder'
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
