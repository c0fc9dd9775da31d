"""Forged info pickles, written opcode by opcode (what a hostile file holds, not what numpy's
pickler writes): shared by the info-limit tests and the second hardening probe."""

import pickle
import struct


def text_op(s: str) -> bytes:
    data = s.encode('utf-8')
    return pickle.BINUNICODE + struct.pack('<I', len(data)) + data


def global_op(module: str, name: str) -> bytes:
    return pickle.GLOBAL + f'{module}\n{name}\n'.encode()


def int_op(n: int) -> bytes:
    return pickle.BININT + struct.pack('<i', n)


def object_array_from_bytes(pointer: bytes = b'\x41' * 8) -> bytes:
    """An info file whose one array is an object array built from raw bytes (a pointer).

    Only globals the old allowlist admitted: ``numpy.dtype`` (BUILD with flags cleared) and
    ``_reconstruct`` + BUILD (``ndarray.__setstate__`` takes the bytes as object pointers).
    """
    dtype = (
        global_op('numpy', 'dtype')
        + text_op('O8')
        + pickle.NEWFALSE
        + pickle.NEWTRUE
        + pickle.TUPLE3
        + pickle.REDUCE
        + pickle.MARK
        + pickle.BININT1
        + b'\x03'
        + text_op('|')
        + pickle.NONE * 3
        + int_op(-1)
        + int_op(-1)
        + pickle.BININT1
        + b'\x00'  # flags 0: numpy no longer treats the items as references
        + pickle.TUPLE
        + pickle.BUILD
    )
    array = (
        global_op('numpy._core.multiarray', '_reconstruct')
        + global_op('numpy', 'ndarray')
        + pickle.BININT1
        + b'\x00'
        + pickle.TUPLE1
        + pickle.SHORT_BINBYTES
        + b'\x01b'
        + pickle.TUPLE3
        + pickle.REDUCE
        + pickle.MARK
        + pickle.BININT1
        + b'\x01'
        + pickle.BININT1
        + b'\x01'
        + pickle.TUPLE1
        + dtype
        + pickle.NEWFALSE
        + pickle.SHORT_BINBYTES
        + bytes([len(pointer)])
        + pointer
        + pickle.TUPLE
        + pickle.BUILD
    )
    return (
        pickle.PROTO
        + b'\x03'
        + pickle.EMPTY_DICT
        + text_op('data_list')
        + pickle.EMPTY_LIST
        + array
        + pickle.APPEND
        + pickle.SETITEM
        + pickle.STOP
    )


def bytearray_of(n: int) -> bytes:
    """A tiny file that asks for ``bytearray(n)`` (n zero bytes)."""
    arg = pickle.encode_long(n)
    return (
        pickle.PROTO
        + b'\x02'
        + global_op('builtins', 'bytearray')
        + pickle.LONG1
        + bytes([len(arg)])
        + arg
        + pickle.TUPLE1
        + pickle.REDUCE
        + pickle.STOP
    )


def fanned_references(levels: int, fan: int = 32) -> bytes:
    """``a0 = 0; a(k+1) = (a(k),) * fan``: fan**levels referents in a few bytes per level."""
    out = pickle.PROTO + b'\x02' + pickle.BININT1 + b'\x00' + pickle.BINPUT + b'\x00'
    for k in range(levels):
        memo = bytes([k])
        out += pickle.MARK + (pickle.BINGET + memo) * fan + pickle.TUPLE
        out += pickle.BINPUT + bytes([k + 1])
    return out + pickle.STOP


def nested_lists(depth: int) -> bytes:
    return (
        pickle.PROTO
        + b'\x02'
        + (pickle.EMPTY_LIST + pickle.MARK) * depth
        + (pickle.APPENDS) * depth
        + pickle.STOP
    )
