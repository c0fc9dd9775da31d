"""Talk2Radar prompt tags, the geometry a prompt constrains, and its rewriting for augmentation.

Two jobs, both on plain strings (no torch, no mmdet3d); the grammar of the synthetic prompts
lives with the generator (:mod:`t2r_plugin.datasets.synthetic.grammar`):

1. **Tags** (:func:`infer_prompt_tags`). The paper splits results by prompts about *motion*,
   *depth* and *velocity*. Talk2Radar does not ship the tags, so they follow a documented
   keyword rule (case-insensitive, whole words):

   - ``velocity``: a number (digits or words: "five", "a few") with a speed unit (``5 m/s``,
     ``18 km/h``, ``kph``, ``mph``, ``metres per second``) or a speed word (speed, velocity,
     fast/faster/fastest, quick/quickly, slow/slower/slowest/slowly).
   - ``depth``: a number (digits or words) with a length unit (``15 m``, ``10 to 20 meters``,
     ``ten metres``; ``m/s`` is a speed)
     or a depth word (depth, distance, distant, farther/farthest, further/furthest,
     nearer/nearest, closer/closest).
   - ``motion``: a motion word (approach*, oncoming, coming, moving/moves/move, leaving/leaves,
     receding, depart*, crossing/cross*, stationary, static, parked, standing, stopped,
     motionless, driving, walking, riding, turning, overtaking, passing, reversing, heading,
     travelling).

   Known limits of the rule: a size such as ``1.8 m tall`` also counts as depth, and "left"
   meaning "departed" is not a motion word (it is treated as a side word, see below).

2. **Geometry constraints and rewriting** used by the prompt-aware augmentations:
   :func:`swap_sides` rewrites left/right words for a BEV horizontal flip (or refuses when a
   word is ambiguous), :func:`rescale_lengths` rewrites metre quantities for a global scaling,
   and :func:`prompt_constraints` says which of position / depth / velocity / motion a prompt
   pins down.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

from t2r_plugin.errors import InvalidInputError

TAGS: Tuple[str, ...] = ('motion', 'depth', 'velocity')

#: A decimal number (regular expression).
NUMBER = r'\d+(?:\.\d+)?'
_SPEED_UNIT = (
    r'(?:m\s*/\s*s|mps|km\s*/\s*h|kmh|kph|mph|'
    r'met(?:er|re)s?\s+per\s+second|kilomet(?:er|re)s?\s+(?:per|an)\s+hour)'
)
# A length unit: 'm' / meter(s) / metre(s) not followed by '/' or 'per' (that would be a speed).
LENGTH_UNIT = r'(?:m|meters?|metres?)\b(?!\s*/|\s+per\b)'

# Numbers written as words ("ten metres", "a few meters", "five metres per second").
_WORD_NUM = (
    r'(?:one|two|three|four|five|six|seven|eight|nine|ten|eleven|twelve|fifteen|'
    r'twenty|thirty|forty|fifty|hundred|a\s+few|several|few)'
)
_SPEED_RE = re.compile(rf'(?:{NUMBER}|\b{_WORD_NUM})\s*{_SPEED_UNIT}(?![a-z])', re.I)
_SPEED_WORDS_RE = re.compile(
    r'\b(?:speed|speeds|velocity|velocities|fast|faster|fastest|quick|quickly|quicker|'
    r'slow|slower|slowest|slowly)\b',
    re.I,
)
_LENGTH_RE = re.compile(rf'(?:{NUMBER}|\b{_WORD_NUM})\s*{LENGTH_UNIT}', re.I)
_DEPTH_WORDS_RE = re.compile(
    r'\b(?:depth|distance|distances|distant|farther|farthest|further|furthest|nearer|'
    r'nearest|closer|closest)\b',
    re.I,
)
_MOTION_WORDS_RE = re.compile(
    r'\b(?:approach|approaches|approached|approaching|oncoming|coming|comes|moving|moves|'
    r'move|moved|leaving|leaves|receding|recedes|depart|departs|departing|departed|'
    r'crossing|cross|crosses|crossed|stationary|static|parked|standing|stopped|motionless|'
    r'driving|drives|walking|walks|riding|rides|turning|turns|overtaking|passing|'
    r'reversing|heading|travelling|traveling)\b',
    re.I,
)


def infer_prompt_tags(prompt: str) -> List[str]:
    """Tags of a prompt by the keyword rule in the module docstring.

    Args:
        prompt: Prompt text.

    Returns:
        Subset of ``['motion', 'depth', 'velocity']`` in that order.
    """
    tags = []
    if _MOTION_WORDS_RE.search(prompt):
        tags.append('motion')
    if _LENGTH_RE.search(prompt) or _DEPTH_WORDS_RE.search(prompt):
        tags.append('depth')
    if _SPEED_RE.search(prompt) or _SPEED_WORDS_RE.search(prompt):
        tags.append('velocity')
    return tags


def validate_tags(tags: Sequence[str], source: str) -> List[str]:
    """Check that ``tags`` is a list of known tags; returns them in canonical order."""
    if isinstance(tags, str) or not all(isinstance(t, str) for t in tags):
        raise InvalidInputError(f'{source}: tags must be a list of strings, got {tags!r}')
    bad = [t for t in tags if t not in TAGS]
    if bad:
        raise InvalidInputError(f'{source}: unknown prompt tags {bad}; allowed: {list(TAGS)}')
    return [t for t in TAGS if t in tags]


# --------------------------------------------------------------------------------------------
# left/right rewriting for horizontal flips

_SIDE_TOKEN_RE = re.compile(
    r'\b(counter-?clockwise|anti-?clockwise|clockwise|left-most|right-most|leftmost|'
    r'rightmost|lefthand|righthand|left|right)\b',
    re.I,
)
_SIDE_SWAP: Dict[str, str] = {
    'left': 'right',
    'right': 'left',
    'leftmost': 'rightmost',
    'rightmost': 'leftmost',
    'left-most': 'right-most',
    'right-most': 'left-most',
    'lefthand': 'righthand',
    'righthand': 'lefthand',
    'clockwise': 'counterclockwise',
    'counterclockwise': 'clockwise',
    'counter-clockwise': 'clockwise',
    'anticlockwise': 'clockwise',
    'anti-clockwise': 'clockwise',
}
# Words before a bare left/right that make it a side word ("on the left", "turning right").
_SIDE_BEFORE = frozenset(
    'the to on at a an your our my his her its their far front rear back upper lower bottom '
    'top turn turns turning turned go goes going head heads heading move moves moving veer '
    'veers veering keep keeps keeping from towards toward and or both extreme'.split()
)
# Words after a bare left/right that make it a side word ("left side", "right of us").
_SIDE_AFTER = frozenset(
    'side sides lane lanes hand of turn turning turns corner edge half part sidewalk pavement '
    'shoulder curb kerb bank and or front rear back area region road street direction wing'.split()
)
# "the car that left", "has left": the verb, not a side.
_LEFT_VERB_BEFORE = frozenset(
    'has have had having just already who that which recently been was were is are be '
    'they he she it we i you'.split()
)
# "right now", "right behind us": the intensifier, not a side.
_RIGHT_INTENSIFIER_AFTER = frozenset(
    'now away behind in next here there at before after beside by ahead on up into under '
    'over above below across alongside near close nearby outside inside opposite'.split()
)


def _neighbour_words(text: str, start: int, end: int) -> Tuple[str, str]:
    """The word before ``text[start:end]`` and the one after ('' at punctuation or the end)."""
    before = text[:start]
    prev_match = re.search(r"([A-Za-z']+)[\s-]*$", before)
    prev = prev_match.group(1).lower() if prev_match else ''
    after = text[end:]
    next_match = re.match(r"[\s-]*([A-Za-z']+)", after)
    nxt = next_match.group(1).lower() if next_match else ''
    return prev, nxt


def _match_case(src: str, repl: str) -> str:
    if src.isupper() and len(src) > 1:
        return repl.upper()
    if src[0].isupper():
        return repl[0].upper() + repl[1:]
    return repl


def _is_side_use(word: str, prev: str, nxt: str) -> bool:
    """Whether a bare ``left``/``right`` is a side word (True) or ambiguous (False)."""
    if word == 'left' and prev in _LEFT_VERB_BEFORE and nxt not in _SIDE_AFTER:
        return False
    if word == 'right' and nxt in _RIGHT_INTENSIFIER_AFTER and prev not in _SIDE_BEFORE:
        return False
    return prev in _SIDE_BEFORE or nxt in _SIDE_AFTER or nxt == ''


def swap_sides(prompt: str) -> Tuple[str, bool]:
    """Rewrite a prompt for a BEV horizontal flip (y -> -y: left and right trade places).

    Swaps left/right, leftmost/rightmost, left-hand/right-hand, left-most/right-most and
    clockwise/counterclockwise, keeping the letter case. A bare "left"/"right" counts as a
    side word only in side context (after the/on/to/our/turning/..., or before side/lane/of/
    hand/...); a verb ("the car that left") or an intensifier ("right behind us") makes the
    prompt ambiguous, and then nothing is rewritten.

    Args:
        prompt: Prompt text.

    Returns:
        ``(rewritten, ok)``: ``ok`` is False when the prompt holds an ambiguous left/right and
        cannot be rewritten safely (the flip must then be skipped); a prompt without side words
        comes back unchanged with ``ok=True``.
    """
    pieces = []
    last = 0
    for match in _SIDE_TOKEN_RE.finditer(prompt):
        token = match.group(1)
        low = token.lower()
        if low in ('left', 'right'):
            prev, nxt = _neighbour_words(prompt, match.start(), match.end())
            if not _is_side_use(low, prev, nxt):
                return prompt, False
        pieces.append(prompt[last : match.start()])
        pieces.append(_match_case(token, _SIDE_SWAP[low]))
        last = match.end()
    pieces.append(prompt[last:])
    return ''.join(pieces), True


# --------------------------------------------------------------------------------------------
# metre rewriting for global scaling

_LENGTH_QTY_RE = re.compile(
    rf'(?P<a>{NUMBER})(?:(?P<sep>\s*(?:-|–|to|and)\s*)(?P<b>{NUMBER}))?(?P<sp>\s*)'
    rf'(?P<unit>{LENGTH_UNIT})',
    re.I,
)
_SPELLED_LENGTH_RE = re.compile(rf'\b{_WORD_NUM}\s+{LENGTH_UNIT}', re.I)
_IMPERIAL_RE = re.compile(rf'{NUMBER}\s*(?:ft|feet|foot|yards?|yd)\b', re.I)


def format_number(value: float) -> str:
    """A number with at most two decimals and no trailing zeros (``12.5``, ``10``)."""
    text = f'{value:.2f}'.rstrip('0').rstrip('.')
    return text if text else '0'


def rescale_lengths(prompt: str, factor: float) -> Optional[str]:
    """Rewrite every metre quantity of a prompt for a global scaling by ``factor``.

    A uniform scaling about the sensor maps every distance d to ``factor * d``, so a prompt
    whose lengths are all written as numbers with a metre unit stays true when those numbers
    are multiplied (ranges such as "10 to 20 m" and "between 10 and 20 meters" scale both
    ends). Speeds (``m/s``, ``km/h``) are left alone. Numbers are written with at most two
    decimals (an error below 5 mm).

    Args:
        prompt: Prompt text.
        factor: Scale factor (> 0).

    Returns:
        The rewritten prompt, or None when a length cannot be rewritten (spelled-out numbers
        such as "ten metres", or imperial units).
    """
    if factor <= 0:
        raise ValueError(f'scale factor must be > 0, got {factor}')
    if _SPELLED_LENGTH_RE.search(prompt) or _IMPERIAL_RE.search(prompt):
        return None

    def repl(m: re.Match) -> str:
        out = format_number(float(m.group('a')) * factor)
        if m.group('b') is not None:
            out += m.group('sep') + format_number(float(m.group('b')) * factor)
        return out + m.group('sp') + m.group('unit')

    return _LENGTH_QTY_RE.sub(repl, prompt)


# --------------------------------------------------------------------------------------------
# which geometry a prompt pins down

_POSITION_RE = re.compile(
    r'\b(?:left|right|leftmost|rightmost|left-most|right-most|lefthand|righthand|ahead|'
    r'front|straight|lane|lanes|middle|center|centre|behind|beside|opposite|side|sides|'
    r'clockwise|counterclockwise|anticlockwise)\b',
    re.I,
)
_CROSSING_RE = re.compile(r'\b(?:crossing|cross|crosses|across|lateral|laterally)\b', re.I)


@dataclass(frozen=True)
class PromptConstraints:
    """Which scene geometry a prompt describes.

    Attributes:
        position: Side / lane / ahead words (changed by rotation and translation; left/right
            by flips).
        depth: Depth words or metre quantities (changed by scaling and translation).
        velocity: Speed words or quantities.
        motion: Motion words.
        crossing: A motion relative to the road direction ("crossing"), which rotation changes.
    """

    position: bool
    depth: bool
    velocity: bool
    motion: bool
    crossing: bool


def prompt_constraints(prompt: str) -> PromptConstraints:
    """The :class:`PromptConstraints` of a prompt (tags by :func:`infer_prompt_tags`)."""
    tags = infer_prompt_tags(prompt)
    return PromptConstraints(
        position=bool(_POSITION_RE.search(prompt)),
        depth='depth' in tags,
        velocity='velocity' in tags,
        motion='motion' in tags,
        crossing=bool(_CROSSING_RE.search(prompt)),
    )


def constrains_position(prompt: str) -> bool:
    """Whether the prompt names a side, lane or "ahead" (flip/rotation sensitive)."""
    return prompt_constraints(prompt).position


def constrains_depth(prompt: str) -> bool:
    """Whether the prompt pins down depth (the ``depth`` tag)."""
    return 'depth' in infer_prompt_tags(prompt)


def constrains_speed(prompt: str) -> bool:
    """Whether the prompt pins down speed (the ``velocity`` tag)."""
    return 'velocity' in infer_prompt_tags(prompt)
