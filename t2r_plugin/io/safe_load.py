r"""Reading info files without executing them, and ids that may name files.

An info file comes from someone else (a download, a colleague, a shared drive), so reading it
must run no code. ``pickle`` runs whatever callable a file names; ``mmengine.load`` on a
``.pkl`` is ``pickle.load``. :func:`load_info_file` reads ``.pkl`` infos with
:class:`InfoUnpickler`, which resolves only the globals that info files written by
``t2r create-data``, mmengine and mmdet3d legitimately hold (the builtin containers and scalars,
numpy arrays, scalars and dtypes) and refuses any other with an error naming the file and the
global. ``.json`` infos (``t2r create-data --format json``) are plain data by construction.

Ids from an info file (``frame_id``, ``prompt_id``, ``sample_idx``) become file names when
label files or pictures are written; they are checked with
:func:`t2r_plugin.io.file_names.check_file_id` (also importable from here).

Light: the standard library only (numpy is imported by the unpickler when an array is read).
"""

from __future__ import annotations

import _compat_pickle
import builtins
import io
import json
import math
import os
import os.path as osp
import pickle
import re
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

from t2r_plugin.errors import InfoLimitError, InvalidInputError, UnsafeFileError
from t2r_plugin.io.file_names import check_file_id

#: File name endings read as pickles and as JSON.
PICKLE_SUFFIXES: Tuple[str, ...] = ('.pkl', '.pickle')
JSON_SUFFIXES: Tuple[str, ...] = ('.json',)

#: The builtin callables an info pickle may name. Each is wrapped (:class:`_Global`): the
#: wrapper checks sizes (``bytes(N)`` / ``bytearray(N)`` would allocate N bytes) and refuses
#: BUILD and NEWOBJ on itself.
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
#: numpy modules of the array and scalar rebuilders (numpy 1.x and 2.x names).
_NUMPY_CORE = ('numpy.core', 'numpy._core')

#: Limits of what an info file may hold; a file beyond one is refused while it loads. They keep
#: a hostile file from taking the machine's memory (``bytearray(N)``, shared references that
#: expand when read, deep nesting) and are stated limits, not measured sizes of real infos
#: (``t2r create-data`` writes lists, no arrays).
MAX_REFERENTS = 20_000_000  # objects as a reader walks them (each shared reference counts)
MAX_DEPTH = 32  # containers inside containers
MAX_ARRAY_ELEMENTS = 50_000_000  # numpy array elements, all arrays together
MAX_BYTES = 64 * 2**20  # one bytes / bytearray / str object

#: numpy dtypes an info array may have: plain numbers and fixed-width text (no pointers,
#: so no object arrays, structured or void dtypes).
_DTYPE_SPEC = re.compile(r'(b1|[iu][1248]|f[248]|c(8|16)|[US][1-9][0-9]{0,2})')


def _latin1_encode(text: str, encoding: str = 'latin1') -> bytes:
    """``_codecs.encode`` as pickle protocol 2 uses it for ``bytes`` (latin-1 only)."""
    if encoding.lower().replace('-', '').replace('_', '') != 'latin1' or not isinstance(text, str):
        raise UnsafeFileError(f'_codecs.encode with encoding {encoding!r} (only latin1)')
    return text.encode('latin1')


def _sized(kind: type) -> Callable[..., Any]:
    """``bytes`` / ``bytearray`` that refuse to make an object over MAX_BYTES."""

    def make(*args: Any) -> Any:
        if args and isinstance(args[0], int) and not isinstance(args[0], bool):
            if not 0 <= args[0] <= MAX_BYTES:
                raise InfoLimitError(
                    f'{kind.__name__}({args[0]}) (one object holds at most {MAX_BYTES} bytes)'
                )
        return kind(*args)

    return make


class _Global:
    """What :class:`InfoUnpickler` returns for an allowed global: a call of ``func``.

    Not a class (NEWOBJ refuses it), without ``__dict__`` and refusing BUILD, so a pickle can
    neither construct through it nor change it; a bare one left in the data is refused.
    """

    __slots__ = ('name', 'func')

    def __init__(self, name: str, func: Callable[..., Any]) -> None:
        self.name, self.func = name, func

    def __call__(self, *args: Any) -> Any:
        return self.func(*args)

    def __setstate__(self, state: Any) -> None:
        raise InfoLimitError(f'BUILD on {self.name}')


class _DTypeSpec:
    """A numpy dtype named by an info pickle: an allowed spec in its canonical form only."""

    __slots__ = ('spec', 'dtype')

    def __init__(self, spec: Any, align: Any = False, copy: Any = True) -> None:
        import numpy as np

        if not isinstance(spec, str) or not _DTYPE_SPEC.fullmatch(spec) or align is not False:
            raise InfoLimitError(
                f'numpy dtype {spec!r} (info arrays hold numbers or fixed-width text only)'
            )
        self.spec, self.dtype = spec, np.dtype(spec)

    def __setstate__(self, state: Any) -> None:
        # The canonical state numpy itself writes for this dtype in one of its byte orders;
        # anything else (flags, item size, fields) is how a forged file corrupts memory.
        for order in '<>|':
            try:
                candidate = self.dtype.newbyteorder(order)
            except ValueError:
                continue
            if type(state) is tuple and state == candidate.__reduce__()[2]:
                self.dtype = candidate
                return
        raise InfoLimitError(f'numpy dtype {self.spec!r} with the state {state!r:.80}')


def _resolve_dtype(value: Any) -> Any:
    if type(value) is not _DTypeSpec:
        raise InfoLimitError(f'a numpy array or scalar whose dtype is a {type(value).__name__}')
    return value.dtype


def _array_from_bytes(data: Any, dtype: Any, shape: Any, fortran: Any) -> Any:
    """A new numpy array built from raw bytes by numpy's own copy (never from pointers)."""
    import numpy as np

    dtype = _resolve_dtype(dtype)
    if type(data) not in (bytes, bytearray):
        raise InfoLimitError(f'a numpy array whose data is a {type(data).__name__}')
    if (
        type(shape) is not tuple
        or len(shape) > MAX_DEPTH
        or not all(type(n) is int and n >= 0 for n in shape)
    ):
        raise InfoLimitError(f'a numpy array of shape {shape!r:.80}')
    count = 1
    for n in shape:
        count *= n
    if count > MAX_ARRAY_ELEMENTS:
        raise InfoLimitError(f'a numpy array of {count} elements (at most {MAX_ARRAY_ELEMENTS})')
    if len(data) != count * dtype.itemsize:
        raise InfoLimitError(
            f'a numpy array of shape {shape} and dtype {dtype} given {len(data)} bytes'
        )
    order = 'F' if fortran in (True, 'F') else 'C'
    flat = np.frombuffer(data, dtype=dtype, count=count) if count else np.empty(0, dtype)
    return flat.reshape(shape, order=order).copy(order=order)


class _ArraySpec:
    """``numpy.ndarray`` as ``_reconstruct`` + BUILD pickle it; rebuilt by our own code."""

    __slots__ = ('array',)

    def __init__(self) -> None:
        self.array = None

    def __setstate__(self, state: Any) -> None:
        if self.array is not None or type(state) is not tuple or len(state) != 5:
            raise InfoLimitError('a numpy array with a state numpy never writes')
        version, shape, dtype, fortran, data = state
        if version != 1 or type(fortran) is not bool:
            raise InfoLimitError('a numpy array with a state numpy never writes')
        self.array = _array_from_bytes(data, dtype, shape, fortran)


def _no_call(*args: Any) -> Any:
    raise InfoLimitError('a call of numpy.ndarray')


class _Rebuilt:
    """A numpy array or scalar our code built (``_frombuffer``, ``scalar``); BUILD refused."""

    __slots__ = ('value',)

    def __init__(self, value: Any) -> None:
        self.value = value

    def __setstate__(self, state: Any) -> None:
        raise InfoLimitError('BUILD on a numpy array or scalar')


_NDARRAY = _Global('numpy.ndarray', _no_call)


def _reconstruct(cls: Any, shape: Any = (0,), typecode: Any = b'b') -> _ArraySpec:
    if cls is not _NDARRAY:
        raise InfoLimitError(f'_reconstruct of {getattr(cls, "name", type(cls).__name__)}')
    return _ArraySpec()


def _scalar(dtype: Any, data: Any = None) -> _Rebuilt:
    if type(data) is not bytes:
        raise InfoLimitError(f'a numpy scalar given {type(data).__name__} data')
    return _Rebuilt(_array_from_bytes(data, dtype, (), False)[()])


def _frombuffer(data: Any, dtype: Any, shape: Any, order: Any) -> _Rebuilt:
    if order not in ('C', 'F'):
        raise InfoLimitError(f'a numpy array of order {order!r:.20}')
    return _Rebuilt(_array_from_bytes(data, dtype, shape, order == 'F'))


def _allowed_global(mod: str, attr: str) -> Optional[_Global]:
    """The wrapper for an allowed global, or None."""
    name = f'{mod}.{attr}'
    if mod == '_codecs' and attr == 'encode':
        return _Global(name, _latin1_encode)
    if mod == 'builtins' and attr in _BUILTINS:
        kind = getattr(builtins, attr)
        return _Global(name, _sized(kind) if attr in ('bytes', 'bytearray') else kind)
    if mod == 'collections' and attr == 'OrderedDict':
        return _Global(name, dict)  # a plain dict keeps the order; nothing to set on it
    if mod == 'numpy' and attr == 'ndarray':
        return _NDARRAY
    if mod == 'numpy' and attr == 'dtype':
        return _Global(name, _DTypeSpec)
    if mod in {f'{core}.multiarray' for core in _NUMPY_CORE}:
        return {'_reconstruct': _Global(name, _reconstruct), 'scalar': _Global(name, _scalar)}.get(
            attr
        )
    if mod in {f'{core}.numeric' for core in _NUMPY_CORE} and attr == '_frombuffer':
        return _Global(name, _frombuffer)
    return None


class InfoUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the globals an info file may hold, as our own code.

    Allowed: the builtin containers and scalars, ``collections.OrderedDict`` (read as a dict),
    numpy arrays, scalars and dtypes of numbers or fixed-width text, and ``_codecs.encode``
    restricted to latin-1 (pickle protocol 2 writes ``bytes`` with it). No global resolves to
    the real callable: each is a wrapper (:class:`_Global`) that builds plain objects, and
    numpy arrays are rebuilt from their raw bytes by :func:`_array_from_bytes` (no object
    dtype, no BUILD state but the canonical one numpy writes). Anything else raises
    :class:`UnsafeFileError` before it is imported. :func:`safe_unpickle` then walks the
    result (:func:`_finish`) within the limits above.
    """

    def find_class(self, module: str, name: str) -> Any:
        """Resolve ``module.name`` if allowed, else raise :class:`UnsafeFileError`."""
        # Python 2 names (``__builtin__``, ``copy_reg``), as protocol 0-2 pickles write them.
        mod, attr = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        mod = _compat_pickle.IMPORT_MAPPING.get(mod, mod)
        found = _allowed_global(mod, attr)
        if found is None:
            raise UnsafeFileError(f'{module}.{name}')
        return found

    def persistent_load(self, pid: Any) -> Any:
        """Refuse persistent ids (info files have none)."""
        raise UnsafeFileError(f'a persistent id {pid!r:.40}')


_SCALARS = (str, int, float, bool, complex, bytes, bytearray, type(None))


class _Walk:
    """The post-load walk: replaces array placeholders, checks types, depth and expansion."""

    def __init__(self) -> None:
        self.memo: Dict[int, Tuple[Any, int]] = {}  # id -> (object as read, referents)
        self.active: set = set()
        self.keep: List[Any] = []  # keeps walked objects alive, so their ids stay unique
        self.elements = 0

    def __call__(self, obj: Any, depth: int = 0) -> Tuple[Any, int]:
        key = id(obj)
        if key in self.memo:
            return self.memo[key]
        if key in self.active:
            raise InfoLimitError('a container that holds itself (a reference cycle)')
        if depth > MAX_DEPTH:
            raise InfoLimitError(f'containers nested deeper than {MAX_DEPTH}')
        kind = type(obj)
        self.active.add(key)
        if kind in _SCALARS:
            if kind in (str, bytes, bytearray) and len(obj) > MAX_BYTES:
                raise InfoLimitError(f'a {kind.__name__} of {len(obj)} (at most {MAX_BYTES})')
            new, size = obj, 1
        elif kind is _ArraySpec:
            if obj.array is None:
                raise InfoLimitError('a numpy array without its data')
            new, size = self._array(obj.array)
        elif kind is _Rebuilt:
            value = obj.value
            new, size = self._array(value) if hasattr(value, 'shape') and value.ndim else (value, 1)
        elif kind is _DTypeSpec:
            new, size = obj.dtype, 1
        elif kind is slice:
            parts = [self(v, depth + 1) for v in (obj.start, obj.stop, obj.step)]
            new, size = slice(*(p[0] for p in parts)), 1 + sum(p[1] for p in parts)
        elif kind is dict:
            size = 1
            items = []
            for k, v in obj.items():
                (nk, ks), (nv, vs) = self(k, depth + 1), self(v, depth + 1)
                size += ks + vs
                items.append((nk, nv))
                self._bound(size)
            try:
                new = dict(items)
            except TypeError:
                raise InfoLimitError('a dict key that is not a plain value') from None
        elif kind in (list, tuple, set, frozenset):
            parts = []
            size = 1
            for v in obj:
                nv, vs = self(v, depth + 1)
                size += vs
                parts.append(nv)
                self._bound(size)
            try:
                new = parts if kind is list else kind(parts)
            except TypeError:
                raise InfoLimitError(f'a {kind.__name__} item that is not a plain value') from None
        else:
            name = obj.name if kind is _Global else kind.__name__
            raise InfoLimitError(f'a bare {name} (info files hold plain data)')
        self._bound(size)
        self.active.discard(key)
        self.memo[key] = (new, size)
        self.keep.append(obj)
        return new, size

    def _array(self, array: Any) -> Tuple[Any, int]:
        self.elements += array.size
        if self.elements > MAX_ARRAY_ELEMENTS:
            raise InfoLimitError(f'numpy arrays of over {MAX_ARRAY_ELEMENTS} elements in all')
        return array, 1

    @staticmethod
    def _bound(size: int) -> None:
        if size > MAX_REFERENTS:
            raise InfoLimitError(
                f'over {MAX_REFERENTS} referents when read (shared references expand)'
            )


def check_plain_data(obj: Any) -> Any:
    """``obj`` as plain data: arrays rebuilt, within the limits; raises InfoLimitError."""
    return _Walk()(obj)[0]


def safe_unpickle(data: Union[bytes, io.BufferedIOBase], source: str) -> Any:
    """Unpickle ``data`` (bytes or a binary file) with :class:`InfoUnpickler`.

    Args:
        data: The pickle.
        source: File name for error messages.

    Raises:
        InvalidInputError: A refused global (naming it), a size or structure beyond the
            limits (``MAX_*`` above), or a file that is not a readable pickle.
    """
    stream = io.BytesIO(data) if isinstance(data, (bytes, bytearray)) else data
    try:
        return check_plain_data(InfoUnpickler(stream).load())
    except UnsafeFileError as err:
        raise InvalidInputError(
            f'{source}: refused to load: the pickle asks for {err}, which an info file never '
            f'holds (info pickles are read with an allowlist: builtin containers and scalars, '
            f'numpy arrays of numbers; see docs/data.md, "Trusted and untrusted files")'
        ) from None
    except InfoLimitError as err:
        raise InvalidInputError(
            f'{source}: refused to load: the pickle holds {err}, which an info file never '
            f'holds (see docs/data.md, "Trusted and untrusted files")'
        ) from None
    except MemoryError:
        raise InvalidInputError(f'{source}: refused to load: out of memory') from None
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
    return load_json_bytes(data, path)


def load_json_bytes(data: bytes, path: str) -> Any:
    """JSON infos (or command files) from ``data``, within the limits of info pickles.

    Raises:
        InvalidInputError: Not UTF-8, not JSON, or nested deeper than ``MAX_DEPTH`` (which
            the ``json`` module would meet as a RecursionError), naming ``path``.
    """
    try:
        return check_plain_data(json.loads(data.decode('utf-8-sig')))
    except RecursionError:
        raise InvalidInputError(
            f'{path}: refused to load: the JSON holds containers nested deeper than {MAX_DEPTH}'
        ) from None
    except InfoLimitError as err:
        raise InvalidInputError(f'{path}: refused to load: the JSON holds {err}') from None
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


#: Keys of a Talk2Radar info sample (every one required) and those that name files; the
#: dataset (:class:`~t2r_plugin.datasets.Talk2RadarDataset`) and ``t2r stats`` use these.
TALK2RADAR_REQUIRED_KEYS = (
    'frame_id',
    'prompt_id',
    'prompt',
    'lidar_points',
    'images',
    'instances',
)
TALK2RADAR_ID_KEYS = ('frame_id', 'prompt_id')
#: The same for a VoD detection info sample (:class:`~t2r_plugin.datasets.VoDDataset`).
VOD_REQUIRED_KEYS = ('frame_id', 'lidar_points', 'images', 'instances')
VOD_ID_KEYS = ('frame_id',)


def _check_instances(value: Any, source: str) -> None:
    """``instances``: a list of dicts whose ``bbox_3d`` (when given) is 7 finite numbers."""
    if not isinstance(value, list):
        raise InvalidInputError(f'{source}: instances is a {type(value).__name__}, not a list')
    for j, inst in enumerate(value):
        where = f'{source}: instances[{j}]'
        if not isinstance(inst, dict):
            raise InvalidInputError(f'{where} is a {type(inst).__name__}, not a dict')
        if 'name' in inst and not isinstance(inst['name'], str):
            raise InvalidInputError(f'{where}: name {inst["name"]!r} is not a string')
        box = inst.get('bbox_3d')
        if box is None:
            continue
        try:
            numbers = [float(v) for v in box]
        except (TypeError, ValueError):
            numbers = []
        if len(numbers) != 7 or any(isinstance(v, (bool, str)) for v in box):
            raise InvalidInputError(f'{where}: bbox_3d {box!r:.80} is not 7 numbers')
        if not all(math.isfinite(v) for v in numbers):
            raise InvalidInputError(f'{where}: bbox_3d {box!r:.80} holds NaN or inf')


def check_info_samples(
    raw: Any,
    source: str,
    required_keys: Sequence[str],
    id_keys: Sequence[str],
    dataset: Optional[str] = None,
) -> Tuple[dict, List[dict]]:
    """The checks every reader of an info file makes: structure, keys, ids, values.

    The datasets (:class:`~t2r_plugin.datasets.VoDDataset` and its subclasses) and
    ``t2r stats --infos`` read info files through this one function.

    Args:
        raw: The file's object (:func:`load_info_file`).
        source: The file, for the messages.
        required_keys: Keys every sample holds.
        id_keys: Keys whose values name files (:func:`check_file_id`); the last one is unique
            per sample (``prompt_id`` of a Talk2Radar file, ``frame_id`` of a VoD file).
        dataset: The expected ``metainfo.dataset``; None leaves the check to the caller.

    Returns:
        ``(metainfo, data_list)``.

    Raises:
        InvalidInputError: Not a dict with a ``metainfo`` dict and a ``data_list`` list, the
            wrong dataset, or a sample that is not a dict, lacks a key, has an id that cannot
            name a file, a bad or repeated ``sample_idx``, a repeated unique id, a prompt that
            is not a string, prompt tags that are not a list of known tags, or instances whose
            boxes are not 7 finite numbers; naming the file and the sample.
    """
    from t2r_plugin.datasets.prompt_tags import validate_tags

    if (
        not isinstance(raw, dict)
        or not isinstance(raw.get('data_list'), list)
        or not isinstance(raw.get('metainfo'), dict)
    ):
        raise InvalidInputError(
            f'{source}: not a {dataset or "Talk2Radar / VoD"} info file (expected a dict with a '
            f'metainfo dict and a data_list list)'
        )
    meta = raw['metainfo']
    if dataset is not None and meta.get('dataset') != dataset:
        raise InvalidInputError(
            f'{source}: metainfo.dataset is {meta.get("dataset")!r}, expected "{dataset}"'
        )
    seen: Dict[str, Dict[Any, int]] = {'sample_idx': {}, **({id_keys[-1]: {}} if id_keys else {})}
    for i, info in enumerate(raw['data_list']):
        where = f'{source}: data_list[{i}]'
        if not isinstance(info, dict):
            raise InvalidInputError(f'{where} is a {type(info).__name__}, not a dict')
        missing = [k for k in required_keys if k not in info]
        if missing:
            raise InvalidInputError(f'{where} lacks {", ".join(missing)}')
        # Ids name label files and pictures downstream: refuse any that could leave a folder.
        for key in id_keys:
            check_file_id(info[key], key, where)
        if 'sample_idx' in info:
            check_sample_idx(info['sample_idx'], where)
        for key, firsts in seen.items():
            if key in info:
                first = firsts.setdefault(str(info[key]), i)
                if first != i:
                    raise InvalidInputError(
                        f'{where}: {key} {info[key]!r} repeats data_list[{first}] (a duplicated '
                        f'sample)'
                    )
        if 'prompt' in info and not (isinstance(info['prompt'], str) and info['prompt'].strip()):
            raise InvalidInputError(f'{where}: prompt {info["prompt"]!r:.80} is not a text')
        if info.get('prompt_tags') is not None:
            validate_tags(info['prompt_tags'], f'{where}: prompt_tags')
        if 'instances' in info:
            _check_instances(info['instances'], where)
    return meta, raw['data_list']
