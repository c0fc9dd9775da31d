r"""Ids that become file names: one check where data enters and again where a file is written.

Prompt ids, frame ids, ``sample_idx`` and Talk2Car command / sample tokens come from files
someone else wrote (info files, Talk2Car command files, a release's folders) and end up as
file names: label files of the metric and the submission, pictures of the visualizer.
:func:`check_file_id` refuses anything that could leave the output folder (``../../x``,
``/etc/x``, ``a\b``) or is not a plain name; :func:`id_file_path` is the one way a writer
turns an id into a path. The converters, the datasets and the metric call
:func:`check_file_id` when they read an id; the writers call :func:`id_file_path`.

Light: the standard library only.
"""

from __future__ import annotations

import os.path as osp
import re
from typing import Any

from t2r_plugin.errors import InvalidInputError

#: A file name made from an id: letters, digits, ``_``, ``-`` and inner dots, 1-128 characters.
FILE_ID = re.compile(r'[A-Za-z0-9_-][A-Za-z0-9_.-]{0,127}')


def check_file_id(value: Any, what: str, source: str) -> str:
    """Check that an id can name a file inside an output folder; returns it as a string.

    Args:
        value: The id (``frame_id``, ``prompt_id``, ``sample_idx``, ``command_token`` ...).
        what: Its key, for the message.
        source: The file (and entry) it comes from, for the message.

    Raises:
        InvalidInputError: An id holding a path separator, ``..``, a NUL, a leading dot,
            characters other than letters, digits, ``_ - .``, or more than 128 characters.
    """
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise InvalidInputError(
            f'{source}: {what} {value!r} is a {type(value).__name__}, not an id'
        )
    text = str(value)
    if not FILE_ID.fullmatch(text) or '..' in text:
        raise InvalidInputError(
            f'{source}: {what} {text[:200]!r} cannot name a file (ids are 1-128 letters, '
            f"digits, '_', '-' and inner '.', without path separators or '..')"
        )
    return text


def id_file_path(folder: str, file_id: Any, suffix: str, what: str = 'id', source: str = '') -> str:
    """``folder/<file_id><suffix>``, after :func:`check_file_id` (the path stays in ``folder``).

    Args:
        folder: The output folder.
        file_id: The id naming the file.
        suffix: The file ending (``'.png'``, ``'.txt'``).
        what: The id's key, for the message.
        source: Where the id comes from, for the message (default: the folder).

    Raises:
        InvalidInputError: The id cannot name a file (see :func:`check_file_id`).
    """
    name = check_file_id(file_id, what, source or f'writing into {folder}') + suffix
    return osp.join(folder, name)
