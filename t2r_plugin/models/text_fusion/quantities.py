"""The lengths and speeds a prompt names: "between 10 and 20 m", "faster than 18 km/h".

A sentence encoder reads "10" and "20" as two tokens among others; the boxes must lie between
10 and 20 m. :func:`prompt_quantities` finds every number with a length or speed unit (the unit
may follow only the last of "5-15 m", "10 to 20 meters"), converts it to metres or m/s, and
describes its context (the two words before it, the word after its unit, its rank among the
prompt's quantities of its kind) by short strings that a module hashes into a learned table
(:class:`~t2r_plugin.models.text_fusion.PromptHeatmapPrior`): whether a number is a lower or an
upper bound is learned from "between", "and", "closer than", ..., its value is used as it is.

Numbers written as words ("ten metres") count; a number without a unit ("the 2 cars") does not.
Plain strings, no torch.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import List, Optional, Tuple

__all__ = ['PromptQuantity', 'prompt_quantities']

_TOKEN = re.compile(
    r'(?P<num>\d+(?:\.\d+)?)'
    r'|(?P<speed>m\s*/\s*s|km\s*/\s*h|mps|kmh|kph|mph)(?![a-z])'
    r'|(?P<word>[a-z]+)'
)
_WORD_NUMBERS = {
    w: float(i)
    for i, w in enumerate(
        'zero one two three four five six seven eight nine ten eleven twelve thirteen '
        'fourteen fifteen sixteen seventeen eighteen nineteen twenty'.split()
    )
}
_WORD_NUMBERS.update(thirty=30.0, forty=40.0, fifty=50.0, sixty=60.0)
_LENGTH_WORDS = frozenset({'m', 'meter', 'meters', 'metre', 'metres'})
_KM_WORDS = frozenset({'km', 'kilometer', 'kilometers', 'kilometre', 'kilometres'})
#: m/s per unit.
_SPEED_FACTORS = {'m/s': 1.0, 'mps': 1.0, 'km/h': 1 / 3.6, 'kmh': 1 / 3.6, 'kph': 1 / 3.6}
_SPEED_FACTORS['mph'] = 0.44704


@dataclass(frozen=True)
class PromptQuantity:
    """A length or speed of a prompt.

    Attributes:
        value: In metres (``kind='length'``) or m/s (``'speed'``).
        kind: ``'length'`` or ``'speed'``.
        rank: Its place among the prompt's quantities of that kind (0 first).
        count: How many quantities of that kind the prompt has.
        context: Strings describing its context, to be hashed: ``kind=``, ``rank=``, ``prev=``
            (the word before it), ``prev2=`` (the two words before it) and ``next=`` (the word
            after its unit); numbers in them read ``#``.
    """

    value: float
    kind: str
    rank: int
    count: int
    context: Tuple[str, ...]


def _tokens(prompt: str) -> List[Tuple[str, str, Optional[float]]]:
    """``(type, text, value)`` tokens: types ``num``, ``length``, ``speed``, ``word``."""
    raw = []
    for m in _TOKEN.finditer(prompt.lower()):
        if m.group('num') is not None:
            raw.append(('num', m.group('num'), float(m.group('num'))))
        elif m.group('speed') is not None:
            raw.append(('speed', re.sub(r'\s+', '', m.group('speed')), None))
        else:
            w = m.group('word')
            raw.append(('num', w, _WORD_NUMBERS[w]) if w in _WORD_NUMBERS else ('word', w, None))
    out: List[Tuple[str, str, Optional[float]]] = []
    i = 0
    while i < len(raw):
        kind, text, value = raw[i]
        nxt = [t[1] for t in raw[i + 1 : i + 3]]
        if kind == 'word' and text in _LENGTH_WORDS | _KM_WORDS:
            if len(nxt) == 2 and nxt[0] == 'per' and nxt[1] in ('second', 'hour'):
                unit = 'm/s' if text in _LENGTH_WORDS and nxt[1] == 'second' else 'km/h'
                out.append(('speed', unit, None))
                i += 3
                continue
            if len(nxt) == 2 and nxt[0] == 'an' and nxt[1] == 'hour' and text in _KM_WORDS:
                out.append(('speed', 'km/h', None))
                i += 3
                continue
            if text in _LENGTH_WORDS:
                out.append(('length', 'm', None))
                i += 1
                continue
        out.append((kind, text, value))
        i += 1
    return out


def prompt_quantities(prompt: str, max_quantities: int = 4) -> List[PromptQuantity]:
    """The lengths and speeds of a prompt, in order (at most ``max_quantities``).

    Args:
        prompt: The prompt.
        max_quantities: Keep the first this many.

    Returns:
        One :class:`PromptQuantity` per number with a length or speed unit.
    """
    tokens = _tokens(prompt)
    found = []  # (token index, value, kind)
    for i, (kind, _text, value) in enumerate(tokens):
        if kind != 'num':
            continue
        unit = None
        j = i + 1
        # "5 m", or the unit of the next number: "5-15 m", "5 to 15 m", "5 and 15 m"
        while j < len(tokens) and unit is None:
            t_kind, t_text, _ = tokens[j]
            if t_kind in ('length', 'speed'):
                unit = (t_kind, t_text, j)
            elif t_kind == 'num' or (t_kind == 'word' and t_text in ('to', 'and') and j > i):
                if t_kind == 'word' and not (j + 1 < len(tokens) and tokens[j + 1][0] == 'num'):
                    break
                j += 1
                continue
            else:
                break
            j += 1
        if unit is None:
            continue
        u_kind, u_text, u_index = unit
        if u_kind == 'length':
            found.append((i, value, 'length', u_index))
        else:
            found.append((i, value * _SPEED_FACTORS[u_text], 'speed', u_index))
    counts = {k: sum(f[2] == k for f in found) for k in ('length', 'speed')}
    ranks = {'length': 0, 'speed': 0}

    def word(k: int) -> str:
        if k < 0 or k >= len(tokens):
            return '^' if k < 0 else '$'
        t_kind, t_text, _ = tokens[k]
        return '#' if t_kind == 'num' else ('<unit>' if t_kind != 'word' else t_text)

    out = []
    for i, value, kind, u_index in found[:max_quantities]:
        rank = ranks[kind]
        ranks[kind] += 1
        context = (
            f'kind={kind}',
            f'rank={kind}:{rank}/{counts[kind]}',
            f'prev={word(i - 1)}',
            f'prev2={word(i - 2)} {word(i - 1)}',
            f'next={word(u_index + 1)}',
        )
        out.append(PromptQuantity(float(value), kind, rank, counts[kind], context))
    return out
