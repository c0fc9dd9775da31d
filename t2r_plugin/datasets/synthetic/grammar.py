"""The prompt grammar of the synthetic generator: kinematics, queries, rendering, parsing.

Structured queries (:class:`GroundingQuery`) over class, side, depth range, speed and motion
are evaluated on object kinematics (:class:`ObjectKinematics`), rendered to English
(:func:`render_query`) and parsed back (:func:`parse_query`), so that the referents of a
synthetic prompt (:func:`referents_of`) are exactly the objects that satisfy it. The rendered
prompts carry the words the keyword rule of :mod:`t2r_plugin.datasets.prompt_tags` tags.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Dict, List, Optional, Sequence, Tuple

from t2r_plugin.datasets.prompt_tags import LENGTH_UNIT, NUMBER, format_number

CATEGORIES: Tuple[str, ...] = ('Pedestrian', 'Cyclist', 'Car')
#: |y| at most this (m, point-sensor frame, y left) is "ahead", beyond it left / right.
AHEAD_HALF_WIDTH = 1.5
#: Speeds below this (m/s) are "stationary".
STATIONARY_SPEED = 0.3
#: cos(velocity, line of sight) above this is "moving away", below minus this "approaching".
RADIAL_COS = 0.5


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
        """Ground speed (m/s)."""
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
        """``left`` / ``right`` beyond :data:`AHEAD_HALF_WIDTH` (m) off the axis, else ``ahead``."""
        if self.y > AHEAD_HALF_WIDTH:
            return 'left'
        if self.y < -AHEAD_HALF_WIDTH:
            return 'right'
        return 'ahead'

    @property
    def motion(self) -> str:
        """``stationary``, ``moving_away``, ``approaching`` or ``crossing`` (see the constants)."""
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
        """The depth interval ``(a, b)`` (m)."""
        return self.a, self.b

    def contains(self, x: float) -> bool:
        """Whether the forward distance ``x`` (m) lies in ``[a, b)``."""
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
        """``value`` in m/s."""
        return self.value / 3.6 if self.unit == 'km/h' else self.value

    def interval(self) -> Tuple[float, float]:
        """The speeds the phrase allows, ``(lo, hi)`` (m/s)."""
        v = self.value_mps
        if self.kind == 'about':
            return max(0.0, v - self.tolerance), v + self.tolerance
        if self.kind == 'faster':
            return v, math.inf
        return 0.0, v

    def contains(self, speed: float) -> bool:
        """Whether ``speed`` (m/s) satisfies the phrase."""
        lo, hi = self.interval()
        if self.kind == 'about':
            return lo <= speed <= hi
        if self.kind == 'faster':
            return speed > lo
        return speed < hi

    def margin(self, speed: float) -> float:
        """Distance (m/s) from the nearest finite positive bound."""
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

    def is_clear(
        self,
        obj: ObjectKinematics,
        side_tol: float = 0.3,
        depth_tol: float = 0.5,
        speed_tol: float = 0.3,
        cos_tol: float = 0.1,
    ) -> bool:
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
            if (
                obj.speed >= STATIONARY_SPEED
                and min(abs(obj.radial_cos - RADIAL_COS), abs(obj.radial_cos + RADIAL_COS))
                < cos_tol
            ):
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
        """How many of side / depth / speed / motion are set."""
        return sum(v is not None for v in (self.side, self.depth, self.speed, self.motion))


_CATEGORY_WORDS: Dict[str, Tuple[Tuple[str, str], ...]] = {
    'Car': (('car', 'cars'), ('vehicle', 'vehicles')),
    'Pedestrian': (('pedestrian', 'pedestrians'), ('person', 'people')),
    'Cyclist': (('cyclist', 'cyclists'), ('bicyclist', 'bicyclists')),
}
_COUNT_WORDS = (
    'zero',
    'one',
    'two',
    'three',
    'four',
    'five',
    'six',
    'seven',
    'eight',
    'nine',
    'ten',
    'eleven',
    'twelve',
)
_SIDE_PHRASES = {
    'left': (
        'on the left',
        'on our left',
        'on the left side',
        'to the left of us',
        'on the left-hand side of the road',
    ),
    'right': (
        'on the right',
        'on our right',
        'on the right side',
        'to the right of us',
        'on the right-hand side of the road',
    ),
    'ahead': ('ahead of us', 'in front of us', 'in our lane'),
}
_MOTION_PHRASES = {
    'approaching': ('approaching us', 'coming towards us', 'that {be} approaching'),
    'moving_away': ('moving away from us', 'heading away from us', 'that {be} moving away from us'),
    'crossing': ('crossing the road', 'crossing our path', 'moving across the road'),
    'stationary': ('that {be} stationary', 'standing still', 'that {be} not moving'),
}
_LEADS = (
    '',
    'Find ',
    'Locate ',
    'Show me ',
    'Please find ',
    'Detect ',
    'I am looking for ',
    'Point out ',
    'Can you find ',
    'Please locate ',
    'Help me find ',
    'Look for ',
    'Please put a box around ',
)
_TAILS = (
    '',
    '',
    '',
    ' in this scene',
    ' in the radar point cloud',
    ' in the current frame',
    ' for me',
    ' if you can',
)


def _depth_phrase(spec: DepthSpec, rng) -> str:
    a, b = format_number(spec.a), format_number(spec.b)
    if spec.kind == 'between':
        forms = (
            f'between {a} and {b} m away',
            f'{a} to {b} meters away',
            f'at a depth of {a} to {b} m',
            f'at a distance of {a}-{b} m',
        )
    elif spec.kind == 'closer':
        forms = (f'closer than {b} m', f'within {b} meters', f'less than {b} m away')
    elif spec.kind == 'farther':
        forms = (f'farther than {a} m', f'more than {a} meters away', f'beyond {a} m')
    else:
        raise ValueError(f'unknown depth kind {spec.kind!r}')
    return forms[rng.integers(len(forms))]


def _speed_phrase(spec: SpeedSpec, rng) -> str:
    v = f'{format_number(spec.value)} {spec.unit}'
    if spec.kind == 'about':
        forms = (f'at about {v}', f'at around {v}', f'with a speed of about {v}')
    elif spec.kind == 'faster':
        forms = (f'faster than {v}', f'at more than {v}')
    elif spec.kind == 'slower':
        forms = (f'slower than {v}', f'at less than {v}')
    else:
        raise ValueError(f'unknown speed kind {spec.kind!r}')
    return forms[rng.integers(len(forms))]


def render_query(
    query: GroundingQuery, num_referents: int, rng, num_in_class: Optional[int] = None
) -> str:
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
        count = (
            _COUNT_WORDS[num_referents] if num_referents < len(_COUNT_WORDS) else str(num_referents)
        )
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


def sample_query(rng, anchor: ObjectKinematics) -> GroundingQuery:
    """A random query that the anchor object satisfies.

    Args:
        rng: ``numpy.random.Generator`` (the frame's generator: its draws are part of the
            synthetic set's seed contract).
        anchor: The object the query is built around.

    Returns:
        A query of the anchor's class with 0-3 of side / depth / motion / speed set.
    """
    kinds = ['side', 'depth', 'motion'] + (['speed'] if anchor.speed >= 0.8 else [])
    k = int(rng.choice([0, 1, 2, 3], p=[0.1, 0.35, 0.35, 0.2]))
    chosen = set(rng.permutation(kinds)[:k].tolist())
    side = anchor.side if 'side' in chosen else None
    motion = anchor.motion if 'motion' in chosen else None
    depth = speed = None
    if 'depth' in chosen:
        x = anchor.x
        kind = rng.choice(['between', 'between', 'closer', 'farther'])
        lo = 5.0 * math.floor(x / 5.0) - 5.0 * rng.integers(0, 2)
        hi = 5.0 * math.ceil(x / 5.0) + 5.0 * rng.integers(0, 2)
        hi = min(hi, 50.0)
        if kind == 'between' and lo >= 5.0:
            depth = DepthSpec('between', lo, hi)
        elif kind == 'farther' and lo >= 5.0:
            depth = DepthSpec('farther', lo, math.inf)
        else:
            depth = DepthSpec('closer', 0.0, hi)
    if 'speed' in chosen:
        v = anchor.speed
        kind = rng.choice(['about', 'about', 'faster', 'slower'])
        if kind == 'about':
            kmh = 5.0 * round(v * 3.6 / 5.0)
            if rng.random() < 0.3 and kmh > 0 and abs(v - kmh / 3.6) < 0.6:
                speed = SpeedSpec('about', kmh, 'km/h')
            else:
                speed = SpeedSpec('about', float(max(1, round(v))), 'm/s')
        elif kind == 'faster' and math.floor(v) >= 1:
            speed = SpeedSpec('faster', float(max(1, math.floor(v) - rng.integers(0, 2))))
        else:
            speed = SpeedSpec('slower', float(math.ceil(v) + rng.integers(0, 2)))
    return GroundingQuery(anchor.category, side=side, depth=depth, speed=speed, motion=motion)


_PARSE_DEPTH_BETWEEN = re.compile(
    rf'(?:between\s+)?({NUMBER})\s*(?:and|to|-)\s*({NUMBER})\s*{LENGTH_UNIT}', re.I
)
_PARSE_DEPTH_CLOSER = re.compile(
    rf'(?:closer than|within|less than)\s+({NUMBER})\s*{LENGTH_UNIT}', re.I
)
_PARSE_DEPTH_FARTHER = re.compile(
    rf'(?:farther than|more than|beyond)\s+({NUMBER})\s*{LENGTH_UNIT}', re.I
)
#: (pattern, value) in the order they are tried: the first that occurs wins.
_PARSE_SIDES = (
    (r'\bleft\b', 'left'),
    (r'\bright\b', 'right'),
    (r'\b(?:ahead of us|in front of us|in our lane)\b', 'ahead'),
)
_PARSE_MOTIONS = (
    (r'\b(?:approaching|coming towards)\b', 'approaching'),
    (r'\baway from us\b', 'moving_away'),
    (r'\b(?:crossing|across the road)\b', 'crossing'),
    (r'\b(?:stationary|standing still|not moving)\b', 'stationary'),
)
_PARSE_SPEED = re.compile(
    rf'(about|around|faster than|more than|slower than|less than)\s+({NUMBER})\s*(m/s|km/h)', re.I
)


def _first_match(text: str, patterns: Sequence[Tuple[str, str]]) -> Optional[str]:
    """The value of the first pattern found in ``text``, or None."""
    return next((value for pattern, value in patterns if re.search(pattern, text)), None)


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
    side = _first_match(low, _PARSE_SIDES)
    motion = _first_match(low, _PARSE_MOTIONS)
    speed = None
    m = _PARSE_SPEED.search(low)
    if m:
        kind = {
            'about': 'about',
            'around': 'about',
            'faster than': 'faster',
            'more than': 'faster',
            'slower than': 'slower',
            'less than': 'slower',
        }[m.group(1)]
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


def referents_of(query: GroundingQuery, objects: Sequence[ObjectKinematics]) -> List[int]:
    """Indices of the objects that satisfy ``query``."""
    return [i for i, obj in enumerate(objects) if query.matches(obj)]


#: The opposite of each side / motion value, for counterfactual prompts.
_OPPOSITE = {
    'left': 'right',
    'right': 'left',
    'approaching': 'moving_away',
    'moving_away': 'approaching',
    'crossing': 'stationary',
    'stationary': 'crossing',
}


def counterfactuals(query: GroundingQuery) -> List[GroundingQuery]:
    """The queries that differ from ``query`` in one attribute, set to its opposite.

    Side left <-> right, motion approaching <-> moving away and crossing <-> stationary,
    depth "closer than b" <-> "farther than b", speed "slower than v" <-> "faster than v"
    (a "between" depth and an "about" speed have no single opposite and give none).

    Args:
        query: A query.

    Returns:
        One query per attribute that has an opposite, in the order side, motion, depth, speed.
    """
    out = []
    if query.side in _OPPOSITE:
        out.append(replace(query, side=_OPPOSITE[query.side]))
    if query.motion in _OPPOSITE:
        out.append(replace(query, motion=_OPPOSITE[query.motion]))
    depth = query.depth
    if depth is not None and depth.kind == 'closer' and math.isfinite(depth.b):
        out.append(replace(query, depth=DepthSpec('farther', depth.b, math.inf)))
    elif depth is not None and depth.kind == 'farther':
        out.append(replace(query, depth=DepthSpec('closer', 0.0, depth.a)))
    speed = query.speed
    if speed is not None and speed.kind in ('slower', 'faster'):
        kind = 'faster' if speed.kind == 'slower' else 'slower'
        out.append(replace(query, speed=replace(speed, kind=kind)))
    return out


def constraints_all_matter(query: GroundingQuery, objects: Sequence[ObjectKinematics]) -> bool:
    """Whether every attribute the query sets excludes an object the rest of it would take.

    A query whose referents are exactly the class's objects, or that stays the same without
    one of its constraints, can be answered without reading that constraint; the
    ``contrastive`` sampling of the generator keeps only queries where each one is needed.

    Args:
        query: A query with at least one constraint.
        objects: The scene's objects.

    Returns:
        False for a query without constraints or with a constraint that changes nothing.
    """
    if query.num_constraints == 0:
        return False
    referents = referents_of(query, objects)
    for name in ('side', 'depth', 'speed', 'motion'):
        if getattr(query, name) is None:
            continue
        if referents_of(replace(query, **{name: None}), objects) == referents:
            return False
    return True
