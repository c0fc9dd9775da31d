"""Talk2Radar prompts: tags, the geometry they constrain, rewriting, and the synthetic grammar.

Three jobs, all on plain strings (no torch, no mmdet3d):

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

3. **The synthetic grammar** (:class:`GroundingQuery`, :func:`render_query`,
   :func:`parse_query`): structured queries over class, side, depth range, speed and motion,
   rendered to English, parsed back, and evaluated on object kinematics, so that the
   referents of a synthetic prompt are exactly the objects that satisfy it.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import Dict, List, Optional, Sequence, Tuple

TAGS: Tuple[str, ...] = ('motion', 'depth', 'velocity')

_NUM = r'\d+(?:\.\d+)?'
_SPEED_UNIT = (r'(?:m\s*/\s*s|mps|km\s*/\s*h|kmh|kph|mph|'
               r'met(?:er|re)s?\s+per\s+second|kilomet(?:er|re)s?\s+(?:per|an)\s+hour)')
# A length unit: 'm' / meter(s) / metre(s) not followed by '/' or 'per' (that would be a speed).
_LENGTH_UNIT = r'(?:m|meters?|metres?)\b(?!\s*/|\s+per\b)'

# Numbers written as words ("ten metres", "a few meters", "five metres per second").
_WORD_NUM = (r'(?:one|two|three|four|five|six|seven|eight|nine|ten|eleven|twelve|fifteen|'
             r'twenty|thirty|forty|fifty|hundred|a\s+few|several|few)')
_SPEED_RE = re.compile(rf'(?:{_NUM}|\b{_WORD_NUM})\s*{_SPEED_UNIT}(?![a-z])', re.I)
_SPEED_WORDS_RE = re.compile(
    r'\b(?:speed|speeds|velocity|velocities|fast|faster|fastest|quick|quickly|quicker|'
    r'slow|slower|slowest|slowly)\b', re.I)
_LENGTH_RE = re.compile(rf'(?:{_NUM}|\b{_WORD_NUM})\s*{_LENGTH_UNIT}', re.I)
_DEPTH_WORDS_RE = re.compile(
    r'\b(?:depth|distance|distances|distant|farther|farthest|further|furthest|nearer|'
    r'nearest|closer|closest)\b', re.I)
_MOTION_WORDS_RE = re.compile(
    r'\b(?:approach|approaches|approached|approaching|oncoming|coming|comes|moving|moves|'
    r'move|moved|leaving|leaves|receding|recedes|depart|departs|departing|departed|'
    r'crossing|cross|crosses|crossed|stationary|static|parked|standing|stopped|motionless|'
    r'driving|drives|walking|walks|riding|rides|turning|turns|overtaking|passing|'
    r'reversing|heading|travelling|traveling)\b', re.I)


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
    from .errors import Talk2RadarDataError
    if isinstance(tags, str) or not all(isinstance(t, str) for t in tags):
        raise Talk2RadarDataError(f'{source}: tags must be a list of strings, got {tags!r}')
    bad = [t for t in tags if t not in TAGS]
    if bad:
        raise Talk2RadarDataError(f'{source}: unknown prompt tags {bad}; allowed: {list(TAGS)}')
    return [t for t in TAGS if t in tags]


# --------------------------------------------------------------------------------------------
# left/right rewriting for horizontal flips

_SIDE_TOKEN_RE = re.compile(
    r'\b(counter-?clockwise|anti-?clockwise|clockwise|left-most|right-most|leftmost|'
    r'rightmost|lefthand|righthand|left|right)\b', re.I)
_SIDE_SWAP: Dict[str, str] = {
    'left': 'right', 'right': 'left', 'leftmost': 'rightmost', 'rightmost': 'leftmost',
    'left-most': 'right-most', 'right-most': 'left-most', 'lefthand': 'righthand',
    'righthand': 'lefthand', 'clockwise': 'counterclockwise',
    'counterclockwise': 'clockwise', 'counter-clockwise': 'clockwise',
    'anticlockwise': 'clockwise', 'anti-clockwise': 'clockwise'}
# Words before a bare left/right that make it a side word ("on the left", "turning right").
_SIDE_BEFORE = frozenset(
    'the to on at a an your our my his her its their far front rear back upper lower bottom '
    'top turn turns turning turned go goes going head heads heading move moves moving veer '
    'veers veering keep keeps keeping from towards toward and or both extreme'.split())
# Words after a bare left/right that make it a side word ("left side", "right of us").
_SIDE_AFTER = frozenset(
    'side sides lane lanes hand of turn turning turns corner edge half part sidewalk pavement '
    'shoulder curb kerb bank and or front rear back area region road street direction wing'
    .split())
# "the car that left", "has left": the verb, not a side.
_LEFT_VERB_BEFORE = frozenset(
    'has have had having just already who that which recently been was were is are be '
    'they he she it we i you'.split())
# "right now", "right behind us": the intensifier, not a side.
_RIGHT_INTENSIFIER_AFTER = frozenset(
    'now away behind in next here there at before after beside by ahead on up into under '
    'over above below across alongside near close nearby outside inside opposite'.split())
_WORD_RE = re.compile(r"[A-Za-z']+")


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
        pieces.append(prompt[last:match.start()])
        pieces.append(_match_case(token, _SIDE_SWAP[low]))
        last = match.end()
    pieces.append(prompt[last:])
    return ''.join(pieces), True


# --------------------------------------------------------------------------------------------
# metre rewriting for global scaling

_LENGTH_QTY_RE = re.compile(
    rf'(?P<a>{_NUM})(?:(?P<sep>\s*(?:-|–|to|and)\s*)(?P<b>{_NUM}))?(?P<sp>\s*)'
    rf'(?P<unit>{_LENGTH_UNIT})', re.I)
_SPELLED_LENGTH_RE = re.compile(rf'\b{_WORD_NUM}\s+{_LENGTH_UNIT}', re.I)
_IMPERIAL_RE = re.compile(rf'{_NUM}\s*(?:ft|feet|foot|yards?|yd)\b', re.I)


def _fmt_number(value: float) -> str:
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
        out = _fmt_number(float(m.group('a')) * factor)
        if m.group('b') is not None:
            out += m.group('sep') + _fmt_number(float(m.group('b')) * factor)
        return out + m.group('sp') + m.group('unit')

    return _LENGTH_QTY_RE.sub(repl, prompt)


# --------------------------------------------------------------------------------------------
# which geometry a prompt pins down

_POSITION_RE = re.compile(
    r'\b(?:left|right|leftmost|rightmost|left-most|right-most|lefthand|righthand|ahead|'
    r'front|straight|lane|lanes|middle|center|centre|behind|beside|opposite|side|sides|'
    r'clockwise|counterclockwise|anticlockwise)\b', re.I)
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
        position=bool(_POSITION_RE.search(prompt)), depth='depth' in tags,
        velocity='velocity' in tags, motion='motion' in tags,
        crossing=bool(_CROSSING_RE.search(prompt)))


def constrains_position(prompt: str) -> bool:
    """Whether the prompt names a side, lane or "ahead" (flip/rotation sensitive)."""
    return prompt_constraints(prompt).position


def constrains_depth(prompt: str) -> bool:
    """Whether the prompt pins down depth (the ``depth`` tag)."""
    return 'depth' in infer_prompt_tags(prompt)


def constrains_speed(prompt: str) -> bool:
    """Whether the prompt pins down speed (the ``velocity`` tag)."""
    return 'velocity' in infer_prompt_tags(prompt)


# --------------------------------------------------------------------------------------------
# synthetic grammar: kinematics, queries, rendering, parsing

CATEGORIES: Tuple[str, ...] = ('Pedestrian', 'Cyclist', 'Car')
#: |y| at most this (m, point-sensor frame, y left) is "ahead", beyond it left / right.
AHEAD_HALF_WIDTH = 1.5
#: Speeds below this (m/s) are "stationary".
STATIONARY_SPEED = 0.3
#: cos(velocity, line of sight) above this is "moving away", below minus this "approaching".
RADIAL_COS = 0.5
MOTIONS: Tuple[str, ...] = ('approaching', 'moving_away', 'crossing', 'stationary')
SIDES: Tuple[str, ...] = ('left', 'right', 'ahead')


@dataclass(frozen=True)
class ObjectKinematics:
    """What the grammar knows about an object (point-sensor frame: x forward, y left).

    Attributes:
        category: Class name.
        x: Forward distance of the box centre (m): the "depth" of the prompts.
        y: Lateral position of the box centre (m, left positive).
        vx: Ground velocity along x (m/s, ego-motion compensated).
        vy: Ground velocity along y (m/s).
    """
    category: str
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)

    @property
    def radial_cos(self) -> float:
        """Cosine between the velocity and the line of sight (0 when not moving)."""
        speed, rng = self.speed, math.hypot(self.x, self.y)
        if speed < 1e-9 or rng < 1e-9:
            return 0.0
        return (self.vx * self.x + self.vy * self.y) / (speed * rng)

    @property
    def side(self) -> str:
        if self.y > AHEAD_HALF_WIDTH:
            return 'left'
        if self.y < -AHEAD_HALF_WIDTH:
            return 'right'
        return 'ahead'

    @property
    def motion(self) -> str:
        if self.speed < STATIONARY_SPEED:
            return 'stationary'
        if self.radial_cos > RADIAL_COS:
            return 'moving_away'
        if self.radial_cos < -RADIAL_COS:
            return 'approaching'
        return 'crossing'

    def flipped(self) -> 'ObjectKinematics':
        """The object after a BEV horizontal flip (y -> -y)."""
        return replace(self, y=-self.y, vy=-self.vy)


@dataclass(frozen=True)
class DepthSpec:
    """A depth phrase: ``between`` [a, b), ``closer`` than b, ``farther`` than a (metres)."""
    kind: str
    a: float = 0.0
    b: float = math.inf

    def interval(self) -> Tuple[float, float]:
        return self.a, self.b

    def contains(self, x: float) -> bool:
        return self.a <= x < self.b

    def margin(self, x: float) -> float:
        """Distance (m) from the nearest finite bound."""
        return min(abs(x - v) for v in (self.a, self.b) if math.isfinite(v) and v > 0)


@dataclass(frozen=True)
class SpeedSpec:
    """A speed phrase: ``about`` v (within 1 m/s), ``faster`` / ``slower`` than v.

    ``value`` is in ``unit`` ('m/s' or 'km/h'); :meth:`interval` is in m/s.
    """
    kind: str
    value: float
    unit: str = 'm/s'
    tolerance: float = 1.0

    @property
    def value_mps(self) -> float:
        return self.value / 3.6 if self.unit == 'km/h' else self.value

    def interval(self) -> Tuple[float, float]:
        v = self.value_mps
        if self.kind == 'about':
            return max(0.0, v - self.tolerance), v + self.tolerance
        if self.kind == 'faster':
            return v, math.inf
        return 0.0, v

    def contains(self, speed: float) -> bool:
        lo, hi = self.interval()
        if self.kind == 'about':
            return lo <= speed <= hi
        if self.kind == 'faster':
            return speed > lo
        return speed < hi

    def margin(self, speed: float) -> float:
        lo, hi = self.interval()
        bounds = [v for v in (lo, hi) if math.isfinite(v) and v > 0]
        return min(abs(speed - v) for v in bounds)


@dataclass(frozen=True)
class GroundingQuery:
    """A structured prompt of the synthetic grammar.

    The referents of a query in a scene are the objects of ``category`` that satisfy every
    constraint that is set (None = unconstrained).
    """
    category: str
    side: Optional[str] = None
    depth: Optional[DepthSpec] = None
    speed: Optional[SpeedSpec] = None
    motion: Optional[str] = None

    def matches(self, obj: ObjectKinematics) -> bool:
        """Whether ``obj`` satisfies the query."""
        if obj.category != self.category:
            return False
        if self.side is not None and obj.side != self.side:
            return False
        if self.depth is not None and not self.depth.contains(obj.x):
            return False
        if self.speed is not None and not self.speed.contains(obj.speed):
            return False
        if self.motion is not None and obj.motion != self.motion:
            return False
        return True

    def is_clear(self, obj: ObjectKinematics, side_tol: float = 0.3, depth_tol: float = 0.5,
                 speed_tol: float = 0.3, cos_tol: float = 0.1) -> bool:
        """Whether ``obj`` is far enough from every decision boundary of the query.

        An object of the query's class that sits on a boundary (e.g. 0.1 m from a depth
        bound) would make the referent set a matter of centimetres; the generator rejects
        such queries. Tolerances: metres for side and depth, m/s for speed, cosine for motion.
        """
        if obj.category != self.category:
            return True
        if self.side is not None and abs(abs(obj.y) - AHEAD_HALF_WIDTH) < side_tol:
            return False
        if self.depth is not None and self.depth.margin(obj.x) < depth_tol:
            return False
        if self.speed is not None and self.speed.margin(obj.speed) < speed_tol:
            return False
        if self.motion is not None:
            if abs(obj.speed - STATIONARY_SPEED) < min(speed_tol, STATIONARY_SPEED):
                return False
            if obj.speed >= STATIONARY_SPEED and min(
                    abs(obj.radial_cos - RADIAL_COS), abs(obj.radial_cos + RADIAL_COS)) < cos_tol:
                return False
        return True

    def tags(self) -> List[str]:
        """The tags the query's text carries (motion / depth / velocity)."""
        tags = []
        if self.motion is not None:
            tags.append('motion')
        if self.depth is not None:
            tags.append('depth')
        if self.speed is not None:
            tags.append('velocity')
        return tags

    def flipped(self) -> 'GroundingQuery':
        """The query that describes the horizontally flipped scene."""
        side = {'left': 'right', 'right': 'left'}.get(self.side, self.side)
        return replace(self, side=side)

    @property
    def num_constraints(self) -> int:
        return sum(v is not None for v in (self.side, self.depth, self.speed, self.motion))


_CATEGORY_WORDS: Dict[str, Tuple[Tuple[str, str], ...]] = {
    'Car': (('car', 'cars'), ('vehicle', 'vehicles')),
    'Pedestrian': (('pedestrian', 'pedestrians'), ('person', 'people')),
    'Cyclist': (('cyclist', 'cyclists'), ('bicyclist', 'bicyclists')),
}
_COUNT_WORDS = ('zero', 'one', 'two', 'three', 'four', 'five', 'six', 'seven', 'eight',
                'nine', 'ten', 'eleven', 'twelve')
_SIDE_PHRASES = {
    'left': ('on the left', 'on our left', 'on the left side', 'to the left of us',
             'on the left-hand side of the road'),
    'right': ('on the right', 'on our right', 'on the right side', 'to the right of us',
              'on the right-hand side of the road'),
    'ahead': ('ahead of us', 'in front of us', 'in our lane'),
}
_MOTION_PHRASES = {
    'approaching': ('approaching us', 'coming towards us', 'that {be} approaching'),
    'moving_away': ('moving away from us', 'heading away from us', 'that {be} moving away from us'),
    'crossing': ('crossing the road', 'crossing our path', 'moving across the road'),
    'stationary': ('that {be} stationary', 'standing still', 'that {be} not moving'),
}
_LEADS = ('', 'Find ', 'Locate ', 'Show me ', 'Please find ', 'Detect ', 'I am looking for ',
          'Point out ', 'Can you find ', 'Please locate ', 'Help me find ', 'Look for ',
          'Please put a box around ')
_TAILS = ('', '', '', ' in this scene', ' in the radar point cloud', ' in the current frame',
          ' for me', ' if you can')


def _depth_phrase(spec: DepthSpec, rng) -> str:
    a, b = _fmt_number(spec.a), _fmt_number(spec.b)
    if spec.kind == 'between':
        forms = (f'between {a} and {b} m away', f'{a} to {b} meters away',
                 f'at a depth of {a} to {b} m', f'at a distance of {a}-{b} m')
    elif spec.kind == 'closer':
        forms = (f'closer than {b} m', f'within {b} meters', f'less than {b} m away')
    elif spec.kind == 'farther':
        forms = (f'farther than {a} m', f'more than {a} meters away', f'beyond {a} m')
    else:
        raise ValueError(f'unknown depth kind {spec.kind!r}')
    return forms[rng.integers(len(forms))]


def _speed_phrase(spec: SpeedSpec, rng) -> str:
    v = f'{_fmt_number(spec.value)} {spec.unit}'
    if spec.kind == 'about':
        forms = (f'at about {v}', f'at around {v}', f'with a speed of about {v}')
    elif spec.kind == 'faster':
        forms = (f'faster than {v}', f'at more than {v}')
    elif spec.kind == 'slower':
        forms = (f'slower than {v}', f'at less than {v}')
    else:
        raise ValueError(f'unknown speed kind {spec.kind!r}')
    return forms[rng.integers(len(forms))]


def render_query(query: GroundingQuery, num_referents: int, rng,
                 num_in_class: Optional[int] = None) -> str:
    """English text of a query.

    Args:
        query: The query.
        num_referents: How many objects it refers to (sets singular/plural and the count).
        rng: ``numpy.random.Generator`` choosing among equivalent wordings.
        num_in_class: Objects of the class in the scene; an unconstrained query that takes
            all of them is written "all the cars".

    Returns:
        One sentence (no newline).
    """
    if num_referents < 1:
        raise ValueError('a rendered prompt must refer to at least one object')
    words = _CATEGORY_WORDS[query.category][rng.integers(len(_CATEGORY_WORDS[query.category]))]
    plural = num_referents > 1
    noun = words[1] if plural else words[0]
    be = 'are' if plural else 'is'
    if plural:
        count = _COUNT_WORDS[num_referents] if num_referents < len(_COUNT_WORDS) else str(
            num_referents)
        if query.num_constraints == 0 and num_in_class == num_referents:
            head = f'all the {noun}' if rng.random() < 0.5 else f'all {count} {noun}'
        else:
            head = f'the {count} {noun}'
    else:
        head = f'the {noun}'
    phrases = []
    if query.side is not None:
        opts = _SIDE_PHRASES[query.side]
        phrases.append(opts[rng.integers(len(opts))])
    if query.motion is not None:
        opts = _MOTION_PHRASES[query.motion]
        phrases.append(opts[rng.integers(len(opts))].format(be=be))
    if query.speed is not None:
        phrases.append(_speed_phrase(query.speed, rng))
    if query.depth is not None:
        phrases.append(_depth_phrase(query.depth, rng))
    # Keep motion before speed ("moving away from us at about 5 m/s"), shuffle the rest.
    if len(phrases) > 1 and rng.random() < 0.5 and query.motion is None:
        rng.shuffle(phrases)
    lead = _LEADS[rng.integers(len(_LEADS))]
    text = ' '.join([head] + phrases)
    if phrases and rng.random() < 0.3 and len(phrases) > 1:
        text = text.replace(' ' + phrases[-1], ', ' + phrases[-1])
    text = (lead + text) if lead else text[0].upper() + text[1:]
    return text + _TAILS[rng.integers(len(_TAILS))] + '.'


_PARSE_DEPTH_BETWEEN = re.compile(
    rf'(?:between\s+)?({_NUM})\s*(?:and|to|-)\s*({_NUM})\s*{_LENGTH_UNIT}', re.I)
_PARSE_DEPTH_CLOSER = re.compile(
    rf'(?:closer than|within|less than)\s+({_NUM})\s*{_LENGTH_UNIT}', re.I)
_PARSE_DEPTH_FARTHER = re.compile(
    rf'(?:farther than|more than|beyond)\s+({_NUM})\s*{_LENGTH_UNIT}', re.I)
_PARSE_SPEED = re.compile(
    rf'(about|around|faster than|more than|slower than|less than)\s+({_NUM})\s*(m/s|km/h)',
    re.I)


def parse_query(text: str) -> GroundingQuery:
    """Parse a prompt of the synthetic grammar back into a :class:`GroundingQuery`.

    Also parses the prompt after :func:`swap_sides` and :func:`rescale_lengths`, which is how
    tests check that augmented prompts still describe their referents.

    Raises:
        ValueError: the text names no class of the grammar.
    """
    low = text.lower()
    category = None
    for cat, forms in _CATEGORY_WORDS.items():
        if any(re.search(rf'\b{w}\b', low) for pair in forms for w in pair):
            category = cat
            break
    if category is None:
        raise ValueError(f'no grammar class word in prompt {text!r}')
    side = None
    if re.search(r'\bleft\b', low):
        side = 'left'
    elif re.search(r'\bright\b', low):
        side = 'right'
    elif re.search(r'\b(?:ahead of us|in front of us|in our lane)\b', low):
        side = 'ahead'
    motion = None
    if re.search(r'\b(?:approaching|coming towards)\b', low):
        motion = 'approaching'
    elif re.search(r'\baway from us\b', low):
        motion = 'moving_away'
    elif re.search(r'\b(?:crossing|across the road)\b', low):
        motion = 'crossing'
    elif re.search(r'\b(?:stationary|standing still|not moving)\b', low):
        motion = 'stationary'
    speed = None
    m = _PARSE_SPEED.search(low)
    if m:
        kind = {'about': 'about', 'around': 'about', 'faster than': 'faster',
                'more than': 'faster', 'slower than': 'slower', 'less than': 'slower'}[m.group(1)]
        speed = SpeedSpec(kind, float(m.group(2)), m.group(3))
    depth = None
    m = _PARSE_DEPTH_BETWEEN.search(low)
    if m:
        depth = DepthSpec('between', float(m.group(1)), float(m.group(2)))
    else:
        m = _PARSE_DEPTH_CLOSER.search(low)
        if m:
            depth = DepthSpec('closer', 0.0, float(m.group(1)))
        else:
            m = _PARSE_DEPTH_FARTHER.search(low)
            if m:
                depth = DepthSpec('farther', float(m.group(1)), math.inf)
    return GroundingQuery(category, side=side, depth=depth, speed=speed, motion=motion)


@dataclass
class QueryCandidate:
    """A query with its referents in one scene (indices into the scene's object list)."""
    query: GroundingQuery
    referents: List[int] = field(default_factory=list)


def referents_of(query: GroundingQuery, objects: Sequence[ObjectKinematics]) -> List[int]:
    """Indices of the objects that satisfy ``query``."""
    return [i for i, obj in enumerate(objects) if query.matches(obj)]
