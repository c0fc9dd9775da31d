r"""Reading info files without executing them, and ids that may name files.

An info file comes from someone else (a download, a colleague, a shared drive), so reading it
must run no code. ``pickle`` runs whatever callable a file names; ``mmengine.load`` on a
``.pkl`` is ``pickle.load``. :func:`load_info_file` reads ``.pkl`` infos with
:class:`InfoUnpickler`, which resolves only the globals that info files written by
``t2r create-data``, mmengine and mmdet3d legitimately hold (the builtin containers and scalars,
numpy arrays, scalars and dtypes) and refuses any other with an error naming the file and the
global. ``.json`` infos (``t2r create-data --format json``) are plain data by construction.

Ids from an info file (``frame_id``, ``prompt_id``, ``sample_idx``) become file names when
label files or pictures are written; :func:`check_file_id` refuses anything that could leave
the output folder (``../../escaped_0``, ``/etc/x``, ``a\b``) or is not a plain name.

Light: the standard library only (numpy is imported by the unpickler when an array is read).
"""

from __future__ import annotations

import _compat_pickle
import io
import json
import os
import os.path as osp
import pickle
import re
from typing import Any, Dict, Optional, Tuple, Union

from t2r_plugin.errors import InvalidInputError, UnsafeFileError

#: File name endings read as pickles and as JSON.
PICKLE_SUFFIXES: Tuple[str, ...] = ('.pkl', '.pickle')
JSON_SUFFIXES: Tuple[str, ...] = ('.json',)

#: The builtin callables an info pickle may name (containers and scalars: constructing them
#: runs no user code).
_BUILTINS = frozenset(
    (
        'dict',
        'list',
        'tuple',
        'set',
        'frozenset',
        'str',
        'bytes',
        'bytearray',
        'int',
        'float',
        'complex',
        'bool',
        'slice',
    )
)
#: numpy globals of pickled arrays, scalars and dtypes (numpy 1.x and 2.x module names).
_NUMPY = frozenset(
    (
        ('numpy', 'ndarray'),
        ('numpy', 'dtype'),
        ('numpy.core.multiarray', '_reconstruct'),
        ('numpy._core.multiarray', '_reconstruct'),
        ('numpy.core.multiarray', 'scalar'),
        ('numpy._core.multiarray', 'scalar'),
        ('numpy.core.numeric', '_frombuffer'),  # protocol 5 arrays
        ('numpy._core.numeric', '_frombuffer'),
    )
)
_COLLECTIONS = frozenset(('OrderedDict',))

#: A file name made from an id: letters, digits, ``_``, ``-`` and inner dots, 1-128 characters.
_FILE_ID = re.compile(r'[A-Za-z0-9_-][A-Za-z0-9_.-]{0,127}')


def _latin1_encode(text: str, encoding: str = 'latin1') -> bytes:
    """``_codecs.encode`` as pickle protocol 2 uses it for ``bytes`` (latin-1 only)."""
    if encoding.lower().replace('-', '').replace('_', '') != 'latin1' or not isinstance(text, str):
        raise UnsafeFileError(f'_codecs.encode with encoding {encoding!r} (only latin1)')
    return text.encode('latin1')


class InfoUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the globals an info file may hold.

    Allowed: the builtin containers and scalars, ``collections.OrderedDict``, numpy arrays,
    numpy scalars and dtypes (including numpy's concrete ``numpy.dtypes.*DType`` classes), and
    ``_codecs.encode`` restricted to latin-1 (pickle protocol 2 writes ``bytes`` with it).
    Anything else raises :class:`UnsafeFileError` before it is imported.
    """

    def find_class(self, module: str, name: str) -> Any:
        """Resolve ``module.name`` if allowed, else raise :class:`UnsafeFileError`."""
        # Python 2 names (``__builtin__``, ``copy_reg``), as protocol 0-2 pickles write them.
        mod, attr = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        mod = _compat_pickle.IMPORT_MAPPING.get(mod, mod)
        if mod == '_codecs' and attr == 'encode':
            return _latin1_encode
        allowed = (
            (mod == 'builtins' and attr in _BUILTINS)
            or (mod == 'collections' and attr in _COLLECTIONS)
            or (mod, attr) in _NUMPY
            or (mod == 'numpy.dtypes' and re.fullmatch(r'[A-Za-z0-9]+DType', attr) is not None)
        )
        if not allowed:
            raise UnsafeFileError(f'{module}.{name}')
        return super().find_class(module, name)


def safe_unpickle(data: Union[bytes, io.BufferedIOBase], source: str) -> Any:
    """Unpickle ``data`` (bytes or a binary file) with :class:`InfoUnpickler`.

    Args:
        data: The pickle.
        source: File name for error messages.

    Raises:
        InvalidInputError: A refused global (naming it), or a file that is not a readable
            pickle.
    """
    stream = io.BytesIO(data) if isinstance(data, (bytes, bytearray)) else data
    try:
        return InfoUnpickler(stream).load()
    except UnsafeFileError as err:
        raise InvalidInputError(
            f'{source}: refused to load: the pickle asks for {err}, which an info file never '
            f'holds (info pickles are read with an allowlist: builtin containers and scalars, '
            f'numpy arrays; see docs/data.md, "Trusted and untrusted files")'
        ) from None
    except Exception as err:  # truncated or foreign files raise many types
        raise InvalidInputError(
            f'{source}: not a readable info pickle ({type(err).__name__}: {err})'
        ) from None


def _read_bytes(path: str, backend_args: Optional[dict]) -> bytes:
    if backend_args is not None:  # a remote backend (mmengine's file client)
        from mmengine.fileio import get

        return get(path, backend_args=backend_args)
    if not osp.isfile(path):
        raise InvalidInputError(f'{path}: info file not found (write it with `t2r create-data`)')
    with open(path, 'rb') as f:
        return f.read()


def load_info_file(path: Union[str, os.PathLike], backend_args: Optional[dict] = None) -> Any:
    """Read an info file without running any code from it.

    Args:
        path: ``.pkl`` / ``.pickle`` (read with :class:`InfoUnpickler`) or ``.json``.
        backend_args: mmengine file backend arguments for remote paths; None reads a local
            file.

    Returns:
        The file's object (for Talk2Radar infos ``dict(metainfo=..., data_list=[...])``).

    Raises:
        InvalidInputError: Missing file, unsupported ending, refused pickle global, or a
            file that does not decode; always naming the file.
    """
    path = str(path)
    suffix = osp.splitext(path)[1].lower()
    if suffix not in PICKLE_SUFFIXES + JSON_SUFFIXES:
        raise InvalidInputError(
            f'{path}: info files are .pkl or .json (t2r create-data --format), got '
            f'{suffix or "no ending"!r}'
        )
    data = _read_bytes(path, backend_args)
    if suffix in PICKLE_SUFFIXES:
        return safe_unpickle(data, path)
    try:
        return json.loads(data.decode('utf-8-sig'))
    except UnicodeDecodeError as err:
        raise InvalidInputError(
            f'{path}: not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start})'
        ) from None
    except json.JSONDecodeError as err:
        raise InvalidInputError(
            f'{path}:{err.lineno}: not valid JSON ({err.msg}, column {err.colno})'
        ) from None


def info_data_root(path: Union[str, os.PathLike]) -> str:
    """The ``metainfo.data_root`` that ``t2r create-data`` wrote into an info file.

    The dataset root of a config that sets none (the data the file was converted from).

    Raises:
        InvalidInputError: The file is unreadable or names no data root.
    """
    raw = load_info_file(path)
    meta = raw.get('metainfo') if isinstance(raw, dict) else None
    root = meta.get('data_root') if isinstance(meta, dict) else None
    if not isinstance(root, str) or not root:
        raise InvalidInputError(f'{path}: metainfo has no data_root; pass data_root')
    return root


def check_file_id(value: Any, what: str, source: str) -> str:
    """Check that an id can name a file inside an output folder; returns it as a string.

    Args:
        value: The id (``frame_id``, ``prompt_id``, ``sample_idx`` ...).
        what: Its key, for the message.
        source: The info file (and sample), for the message.

    Raises:
        InvalidInputError: An id holding a path separator, ``..``, a NUL, a leading dot,
            characters other than letters, digits, ``_ - .``, or more than 128 characters.
    """
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise InvalidInputError(
            f'{source}: {what} {value!r} is a {type(value).__name__}, not an id'
        )
    text = str(value)
    if not _FILE_ID.fullmatch(text) or '..' in text:
        raise InvalidInputError(
            f'{source}: {what} {text!r} cannot name a file (ids are 1-128 letters, digits, '
            f"'_', '-' and inner '.', without path separators or '..')"
        )
    return text


def check_sample_idx(value: Any, source: str) -> int:
    """A ``sample_idx``: a non-negative integer (also given as a string of digits)."""
    if isinstance(value, bool) or not (
        isinstance(value, int) or (isinstance(value, str) and value.isdigit())
    ):
        raise InvalidInputError(f'{source}: sample_idx {value!r} is not a non-negative integer')
    idx = int(value)
    if idx < 0:
        raise InvalidInputError(f'{source}: sample_idx {value!r} is negative')
    return idx


def info_file_bytes(obj: Dict[str, Any], path: Union[str, os.PathLike]) -> bytes:
    """An info object encoded as its file ending says.

    ``.json``: compact UTF-8; ``.pkl``: pickle protocol 2, as ``mmengine.dump`` writes it. These
    are the two formats every reader takes.
    """
    path = str(path)
    suffix = osp.splitext(path)[1].lower()
    if suffix in JSON_SUFFIXES:
        return json.dumps(obj, separators=(',', ':')).encode('utf-8')
    if suffix in PICKLE_SUFFIXES:
        return pickle.dumps(obj, protocol=2)
    raise InvalidInputError(f'{path}: info files are .pkl or .json, got {suffix!r}')
