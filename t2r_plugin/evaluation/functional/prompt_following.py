"""Counterfactual prompt following: does the answer move when one word of the prompt changes?

On a frame of the synthetic generator (whose scenes know every object's class, position and
ground velocity) the same class is asked for twice, with prompts that differ in one
attribute, e.g. "the cars on the left" and "the cars on the right". For attribute value ``a``
and its opposite ``a'`` (both present among the frame's objects of that class, none of them
near a decision boundary of the grammar):

    share(P, a)  = sum_i s_i [answer i satisfies a] / sum_i s_i       (answers of prompt P,
                                                                        scores s_i)
    contrast(A)  = share(P_a, a) - share(P_a', a)

pooled over frames and over both orders of every pair (numerators and denominators summed
before the division). A text-blind model gives the same answers to both prompts, so its
contrast is 0; a model whose answers under ``P_a`` all satisfy ``a`` and under ``P_a'`` none
does gets 1.

What an answer satisfies: side (left / right, the grammar's ``|y| > 1.5 m``) and depth band from
the predicted box centre; motion (approaching / moving away / crossing / stationary) and speed
band from the nearest object of the scene within :data:`MATCH_RADIUS` m (an answer matching
no object satisfies no motion or speed); class from the predicted label. The grammar has no
count constraint (its count words follow from the referent set), so there is no count pair.

Every prompt is also scored as a grounding query: the referent-level AP (:func:`referent_ap`)
of each attribute's prompts, the referents being the objects of the asked class with the asked
value.

Prompts come in two wordings: the grammar's (:func:`~..datasets.synthetic.grammar.render_query`)
and :data:`PARAPHRASES`, phrasings the generator never writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from t2r_plugin.datasets.synthetic.grammar import (
    CATEGORIES,
    DepthSpec,
    GroundingQuery,
    ObjectKinematics,
    SpeedSpec,
    render_query,
)

#: The attributes of the benchmark, in table order.
ATTRIBUTES = ('side', 'depth', 'motion', 'speed', 'class')
WORDINGS = ('grammar', 'paraphrase')
#: An answer within this BEV distance (m) of an object's centre is that object.
MATCH_RADIUS = 2.0
#: Depth bands (m, forward distance of the box centre) and speed bands (m/s) of the pairs.
DEPTH_BANDS = {'near': (5.0, 15.0), 'far': (25.0, 40.0)}
SPEED_BANDS = {'slow': ('slower', 1.0), 'fast': ('faster', 3.0)}
#: The values of every attribute whose pairs are asked.
VALUES = {
    'side': ('left', 'right'),
    'depth': tuple(DEPTH_BANDS),
    'motion': ('approaching', 'moving_away', 'crossing', 'stationary'),
    'speed': tuple(SPEED_BANDS),
    'class': CATEGORIES,
}

_PLURAL = {'Car': 'cars', 'Pedestrian': 'pedestrians', 'Cyclist': 'cyclists'}
#: Paraphrases (not the generator's phrases) of every attribute value; ``{n}`` is the plural
#: noun of the class. The class attribute uses other nouns.
PARAPHRASES: Dict[str, Dict[str, Tuple[str, ...]]] = {
    'side': {
        'left': ('Which {n} are to the left of the ego vehicle?', 'Mark the {n} left of the radar'),
        'right': (
            'Which {n} are to the right of the ego vehicle?',
            'Mark the {n} right of the radar',
        ),
    },
    'depth': {
        'near': ('The {n} at a range of 5 to 15 meters', 'Spot {n} roughly 5-15 m in front'),
        'far': ('The {n} at a range of 25 to 40 meters', 'Spot {n} roughly 25-40 m in front'),
    },
    'motion': {
        'approaching': ('The {n} getting closer to us', 'Spot {n} heading for the ego car'),
        'moving_away': ('The {n} getting farther from us', 'Spot {n} receding from the radar'),
        'crossing': ('The {n} passing from side to side', 'Spot {n} moving sideways in front'),
        'stationary': ('The {n} that are motionless', 'Spot {n} with zero speed'),
    },
    'speed': {
        'slow': ('The {n} going under 1 m/s', 'Spot {n} travelling below 1 m/s'),
        'fast': ('The {n} going over 3 m/s', 'Spot {n} travelling above 3 m/s'),
    },
    'class': {
        'Car': ('Every automobile in view', 'Spot all motor vehicles'),
        'Pedestrian': ('Every person on foot in view', 'Spot all walkers'),
        'Cyclist': ('Every bike rider in view', 'Spot all people riding bicycles'),
    },
}


def query_of(attribute: str, value: str, category: str) -> GroundingQuery:
    """The grammar query that asks for ``value`` of ``attribute`` among ``category`` objects."""
    if attribute == 'side':
        return GroundingQuery(category, side=value)
    if attribute == 'depth':
        lo, hi = DEPTH_BANDS[value]
        return GroundingQuery(category, depth=DepthSpec('between', lo, hi))
    if attribute == 'motion':
        return GroundingQuery(category, motion=value)
    if attribute == 'speed':
        kind, v = SPEED_BANDS[value]
        return GroundingQuery(category, speed=SpeedSpec(kind, v))
    if attribute == 'class':
        return GroundingQuery(value)
    raise ValueError(f'unknown attribute {attribute!r}; expected one of {ATTRIBUTES}')


@dataclass
class CounterfactualPrompt:
    """One prompt of a counterfactual pair.

    Attributes:
        attribute: One of :data:`ATTRIBUTES`.
        value: The value it asks for (e.g. ``'left'``).
        category: The class asked for (for ``class`` prompts, ``value``).
        wording: ``'grammar'`` or ``'paraphrase'``.
        text: The prompt.
        referents: Indices of the frame's objects that satisfy it.
    """

    attribute: str
    value: str
    category: str
    wording: str
    text: str
    referents: List[int]


@dataclass
class FramePairs:
    """The counterfactual prompts of one frame.

    Attributes:
        objects: The frame's objects.
        prompts: Every prompt; prompts of one ``(attribute, category, wording)`` with different
            values are the frame's pairs.
    """

    objects: List[ObjectKinematics]
    prompts: List[CounterfactualPrompt] = field(default_factory=list)


def counterfactual_prompts(
    objects: Sequence[ObjectKinematics], rng: np.random.Generator
) -> FramePairs:
    """The counterfactual prompts a frame supports, in both wordings.

    A value is asked for a class when at least one object of the class has it, another value
    of the attribute is also present, and no object of the class sits near a decision boundary
    of the query (``GroundingQuery.is_clear``). Class prompts need two classes present.

    Args:
        objects: The frame's objects (point-sensor frame).
        rng: Chooses among equivalent wordings.

    Returns:
        The frame's prompts.
    """
    objects = list(objects)
    out = FramePairs(objects)
    present = sorted({o.category for o in objects}, key=CATEGORIES.index)
    for attribute in ATTRIBUTES:
        groups = [(None, present)] if attribute == 'class' else [(c, None) for c in present]
        for category, values in groups:
            asked = []
            for value in VALUES[attribute]:
                if values is not None and value not in values:
                    continue
                query = query_of(attribute, value, category or value)
                referents = [i for i, o in enumerate(objects) if query.matches(o)]
                if referents and all(query.is_clear(o) for o in objects):
                    asked.append((value, query, referents))
            if len(asked) < 2:
                continue
            for value, query, referents in asked:
                cat = query.category
                num_in_class = sum(o.category == cat for o in objects)
                grammar = render_query(query, len(referents), rng, num_in_class=num_in_class)
                forms = PARAPHRASES[attribute][value]
                para = forms[rng.integers(len(forms))].format(n=_PLURAL[cat])
                for wording, text in (('grammar', grammar), ('paraphrase', para)):
                    out.prompts.append(
                        CounterfactualPrompt(attribute, value, cat, wording, text, referents)
                    )
    return out


def answer_satisfies(
    attribute: str,
    value: str,
    centers: np.ndarray,
    labels: np.ndarray,
    objects: Sequence[ObjectKinematics],
    class_names: Sequence[str] = CATEGORIES,
) -> np.ndarray:
    """Which answers have ``value`` of ``attribute``.

    Args:
        attribute: One of :data:`ATTRIBUTES`.
        value: One of its :data:`VALUES`.
        centers: ``(N, 2)`` predicted box centres x, y (m, point-sensor frame).
        labels: ``(N,)`` predicted class indices into ``class_names``.
        objects: The frame's objects (for motion and speed: the matched object's).
        class_names: The model's classes.

    Returns:
        ``(N,)`` bool.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    if attribute == 'side':
        probe = [ObjectKinematics('Car', float(x), float(y)).side for x, y in centers]
        return np.array([s == value for s in probe], dtype=bool)
    if attribute == 'depth':
        lo, hi = DEPTH_BANDS[value]
        return (centers[:, 0] >= lo) & (centers[:, 0] < hi)
    if attribute == 'class':
        return np.array([class_names[int(i)] == value for i in labels], dtype=bool)
    if attribute not in ('motion', 'speed'):
        raise ValueError(f'unknown attribute {attribute!r}; expected one of {ATTRIBUTES}')
    out = np.zeros(len(centers), dtype=bool)
    if not objects or not len(centers):
        return out
    nearest, distance = _nearest_objects(centers, objects)
    for i, (j, d) in enumerate(zip(nearest, distance)):
        if d > MATCH_RADIUS:
            continue
        obj = objects[j]
        if attribute == 'motion':
            out[i] = obj.motion == value
        else:
            out[i] = query_of('speed', value, obj.category).speed.contains(obj.speed)
    return out


def _nearest_objects(
    centers: np.ndarray, objects: Sequence[ObjectKinematics]
) -> Tuple[np.ndarray, np.ndarray]:
    """``(N,)`` index of the object nearest to each ``(N, 2)`` centre and its BEV distance (m).

    ``objects`` must not be empty.
    """
    obj_xy = np.array([[o.x, o.y] for o in objects])
    dist = np.linalg.norm(centers[:, None, :] - obj_xy[None], axis=-1)
    nearest = dist.argmin(axis=1)
    return nearest, dist[np.arange(len(centers)), nearest]


def contrast(
    asked: Iterable[Tuple[np.ndarray, np.ndarray]],
    opposite: Iterable[Tuple[np.ndarray, np.ndarray]],
) -> float:
    """Pooled contrast: score-weighted share satisfying ``a`` under ``P_a`` minus under ``P_a'``.

    Args:
        asked: One ``(scores (N,), satisfies_a (N,) bool)`` per pair instance: the answers of
            the prompt that asks for ``a``.
        opposite: The same instances, in the same order: the answers of the opposite prompt,
            judged for ``a`` too.

    Returns:
        In [-1, 1]; NaN when either side has no answer at all.
    """

    def pooled(items) -> float:
        num = den = 0.0
        for scores, sat in items:
            scores = np.asarray(scores, dtype=np.float64)
            num += float((scores * np.asarray(sat, dtype=bool)).sum())
            den += float(scores.sum())
        return num / den if den > 0 else math.nan

    return pooled(asked) - pooled(opposite)


def referent_ap(
    predictions: Sequence[Tuple[np.ndarray, np.ndarray, np.ndarray]],
    referents: Sequence[np.ndarray],
    categories: Sequence[int],
    radius: float = MATCH_RADIUS,
) -> float:
    """Referent-level AP of a group of prompts (BEV centre-distance matching).

    An answer is a true positive when it has the asked class and lies within ``radius`` m of
    a still unmatched referent of its prompt (answers taken by score over the whole group);
    AP is the area under the interpolated precision-recall curve (all points).

    Args:
        predictions: Per prompt ``(centers (N, 2), scores (N,), labels (N,))``.
        referents: Per prompt ``(M, 2)`` referent centres x, y (m).
        categories: Per prompt the asked class index.
        radius: Match radius (m).

    Returns:
        AP in [0, 1]; NaN without referents.
    """
    entries = []  # (score, prompt, index)
    for p, (_centers, scores, _labels) in enumerate(predictions):
        entries.extend((float(s), p, i) for i, s in enumerate(scores))
    num_gt = sum(len(r) for r in referents)
    if num_gt == 0:
        return math.nan
    entries.sort(key=lambda e: -e[0])
    taken = [np.zeros(len(r), dtype=bool) for r in referents]
    tp = np.zeros(len(entries))
    for k, (_s, p, i) in enumerate(entries):
        centers, _scores, labels = predictions[p]
        if int(labels[i]) != int(categories[p]) or not len(referents[p]):
            continue
        d = np.linalg.norm(np.asarray(referents[p])[:, :2] - np.asarray(centers[i])[:2], axis=1)
        d[taken[p]] = np.inf
        j = int(d.argmin())
        if d[j] <= radius:
            taken[p][j] = True
            tp[k] = 1
    if not len(entries):
        return 0.0
    cum_tp = np.cumsum(tp)
    recall = cum_tp / num_gt
    precision = cum_tp / np.arange(1, len(entries) + 1)
    # interpolated precision, integrated over recall
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    recall = np.concatenate([[0.0], recall])
    return float(np.sum((recall[1:] - recall[:-1]) * precision))


@dataclass
class PromptAnswer:
    """A counterfactual prompt and the model's answers to it on its frame."""

    frame: int
    prompt: CounterfactualPrompt
    centers: np.ndarray
    scores: np.ndarray
    labels: np.ndarray


def summarize(
    answers: Sequence[PromptAnswer],
    objects_of: Dict[int, Sequence[ObjectKinematics]],
    class_names: Sequence[str] = CATEGORIES,
) -> Dict[str, Dict[str, Dict[str, float]]]:
    """Contrast, referent-level AP and pair count per wording and attribute.

    Args:
        answers: Every prompt's answers.
        objects_of: The objects of every frame.
        class_names: The model's classes.

    Returns:
        ``{wording: {attribute: {'contrast', 'ap', 'pairs', 'prompts', 'answers',
        'referents', 'unanswered', 'on_objects', 'on_referents', 'on_class_others',
        'on_other_classes', 'by_pair'}}}`` (NaN where an attribute has no pair;
        ``answers``, ``referents``, ``unanswered``, ``on_objects``, ``on_referents``,
        ``on_class_others`` and ``on_other_classes`` from :func:`_answer_counts`;
        ``by_pair``: ``{'a / b': {'contrast', 'pairs'}}``, the contrast of the pair instances
        that ask ``a`` against ``b`` only, e.g. ``'crossing / stationary'``).
    """
    groups: Dict[tuple, Dict[str, PromptAnswer]] = {}
    for a in answers:
        p = a.prompt
        key = (p.wording, p.attribute, a.frame, p.category if p.attribute != 'class' else '')
        groups.setdefault(key, {})[p.value] = a
    out: Dict[str, Dict[str, Dict[str, float]]] = {}
    for wording in WORDINGS:
        out[wording] = {}
        for attribute in ATTRIBUTES:
            asked, opposite, pairs = [], [], 0
            by_pair: Dict[Tuple[str, str], Tuple[list, list]] = {}
            for (w, att, frame, _cat), by_value in groups.items():
                if w != wording or att != attribute:
                    continue
                objects = objects_of[frame]
                for a, ans_a in by_value.items():
                    for b, ans_b in by_value.items():
                        if a == b:
                            continue
                        pairs += 1
                        mine = by_pair.setdefault((a, b), ([], []))
                        for target, own, ans in (
                            (asked, mine[0], ans_a),
                            (opposite, mine[1], ans_b),
                        ):
                            sat = answer_satisfies(
                                attribute, a, ans.centers, ans.labels, objects, class_names
                            )
                            target.append((ans.scores, sat))
                            own.append(target[-1])
            chosen = [
                a
                for a in answers
                if a.prompt.wording == wording and a.prompt.attribute == attribute
            ]
            ap = referent_ap(
                [(a.centers, a.scores, a.labels) for a in chosen],
                [
                    np.array(
                        [
                            [objects_of[a.frame][i].x, objects_of[a.frame][i].y]
                            for i in a.prompt.referents
                        ]
                    ).reshape(-1, 2)
                    for a in chosen
                ],
                [list(class_names).index(a.prompt.category) for a in chosen],
            )
            out[wording][attribute] = dict(
                contrast=contrast(asked, opposite) if pairs else math.nan,
                ap=ap,
                pairs=pairs // 2,
                prompts=len(chosen),
                **_answer_counts(chosen, objects_of),
                by_pair={
                    f'{a} / {b}': dict(contrast=contrast(*lists), pairs=len(lists[0]))
                    for (a, b), lists in sorted(
                        by_pair.items(), key=lambda kv: _pair_order(attribute, kv[0])
                    )
                },
            )
    return out


def _pair_order(attribute: str, pair: Tuple[str, str]) -> Tuple[int, int]:
    """Sort key of an ordered value pair: the attribute's value order."""
    values = list(VALUES[attribute])
    return values.index(pair[0]), values.index(pair[1])


def evaluate_prompt_following(
    cfg,
    checkpoint: Optional[str],
    data_root: str,
    seed: int,
    sensor: str = 'radar_5frames',
    max_frames: Optional[int] = None,
    split: str = 'val',
    device: str = 'cpu',
    prompts_per_frame: int = 3,
    prompt_sampling: str = 'random',
) -> Dict[str, object]:
    """Run a trained model on the counterfactual prompts of a synthetic set's frames.

    The frames' objects are rebuilt by :func:`~..datasets.synthetic.synthesize_frame` from
    ``seed`` (checked against the prompts written to ``data_root``).

    Args:
        cfg: The model's config (path or ``Config``).
        checkpoint: Its weights.
        data_root: The synthetic set (``t2r synth`` output).
        seed: The seed it was written with.
        sensor: Its point folder.
        max_frames: Use the first N frames of the split only.
        split: ``'val'`` (or ``'train'``).
        device: Torch device.
        prompts_per_frame: The set's ``--prompts-per-frame`` (to rebuild its frames).
        prompt_sampling: The set's ``--prompt-sampling`` (the same).

    Returns:
        ``dict(summary=summarize(...), frames=, prompts=, seconds_per_prompt=)``.

    Raises:
        ValueError: The rebuilt frames do not match the set's prompts (wrong seed).
    """
    import os.path as osp
    import time

    from t2r_plugin.apis import Talk2RadarInferencer
    from t2r_plugin.datasets.synthetic import synthesize_frame

    split_file = osp.join(data_root, sensor, 'ImageSets', f'{split}.txt')
    with open(split_file) as f:
        frame_ids = [line.strip() for line in f if line.strip()]
    if max_frames:
        frame_ids = frame_ids[:max_frames]
    inferencer = Talk2RadarInferencer(cfg, checkpoint, device=device)
    rng = np.random.default_rng(seed)
    answers: List[PromptAnswer] = []
    objects_of: Dict[int, List[ObjectKinematics]] = {}
    seconds = 0.0
    for fid in frame_ids:
        index = int(fid)
        frame = synthesize_frame(
            index,
            seed=seed,
            sensor=sensor,
            prompts_per_frame=prompts_per_frame,
            prompt_sampling=prompt_sampling,
        )
        prompt_file = osp.join(data_root, sensor, 'training', 'prompt', f'{fid}.txt')
        if osp.isfile(prompt_file):
            with open(prompt_file) as f:
                written = f.read().strip()
            if frame.prompts and written != frame.prompts[0].text.strip():
                raise ValueError(
                    f'{prompt_file}: the frame rebuilt with seed {seed} has another prompt; '
                    f'pass the seed and prompt sampling the set was written with'
                )
        objects = [o.kinematics for o in frame.objects]
        objects_of[index] = objects
        pairs = counterfactual_prompts(objects, rng)
        if not pairs.prompts:
            continue
        path = osp.join(data_root, sensor, 'training', 'velodyne', f'{fid}.bin')
        t0 = time.perf_counter()
        results = inferencer(path, [p.text for p in pairs.prompts])
        seconds += time.perf_counter() - t0
        for p, res in zip(pairs.prompts, results):
            boxes = np.asarray(res['bboxes_3d'], dtype=np.float64).reshape(-1, 7)
            answers.append(
                PromptAnswer(
                    index,
                    p,
                    boxes[:, :2],
                    np.asarray(res['scores_3d'], dtype=np.float64),
                    np.asarray(res['labels_3d'], dtype=np.int64),
                )
            )
    summary = summarize(answers, objects_of, inferencer.class_names)
    return dict(
        summary=summary,
        frames=len(frame_ids),
        prompts=len(answers),
        seconds_per_prompt=seconds / max(1, len(answers)),
    )


def _answer_counts(
    chosen: Sequence[PromptAnswer], objects_of: Dict[int, Sequence[ObjectKinematics]]
) -> Dict[str, float]:
    """How many boxes the prompts get and where their score lies.

    An answer is the frame object nearest to its box centre when that is within
    :data:`MATCH_RADIUS`, else off the objects. The shares say what caps a contrast: score off
    the objects or on another class satisfies no motion or speed whatever the prompt, score on
    the class's other objects is the prompt not followed, and a prompt without a box counts
    in no share.

    Returns:
        ``answers``: boxes per prompt; ``referents``: referents per prompt; ``unanswered``:
        the share of the prompts without a box; ``on_objects``: the share of the answers'
        summed score on one of the frame's objects, split into ``on_referents`` (one of the
        prompt's referents), ``on_class_others`` (another object of the asked class) and
        ``on_other_classes``; NaN where there is no prompt (the shares also where there is no
        score).
    """
    shares = ('on_objects', 'on_referents', 'on_class_others', 'on_other_classes')
    if not chosen:
        return dict.fromkeys(('answers', 'referents', 'unanswered', *shares), math.nan)
    total = 0.0
    mass = dict.fromkeys(shares[1:], 0.0)
    for a in chosen:
        scores = np.asarray(a.scores, dtype=np.float64)
        objects = objects_of[a.frame]
        if not len(scores):
            continue
        total += float(scores.sum())
        if not objects:
            continue
        centers = np.asarray(a.centers, dtype=np.float64).reshape(-1, 2)
        nearest, distance = _nearest_objects(centers, objects)
        for score, j, d in zip(scores, nearest, distance, strict=True):
            if d > MATCH_RADIUS:
                continue
            if j in a.prompt.referents:
                mass['on_referents'] += float(score)
            elif objects[j].category == a.prompt.category:
                mass['on_class_others'] += float(score)
            else:
                mass['on_other_classes'] += float(score)
    out = dict(
        answers=sum(len(a.scores) for a in chosen) / len(chosen),
        referents=sum(len(a.prompt.referents) for a in chosen) / len(chosen),
        unanswered=sum(not len(a.scores) for a in chosen) / len(chosen),
        on_objects=sum(mass.values()) / total if total > 0 else math.nan,
    )
    out.update({k: v / total if total > 0 else math.nan for k, v in mass.items()})
    return out


def _table(
    names: Sequence[str], title: str, width: int, rows: Iterable[Tuple[str, List[str]]]
) -> List[str]:
    """Table lines: a head of the model names, then ``(label, one cell per model)`` rows."""
    col = max(14, *(len(n) + 2 for n in names))
    head = f'{title:<{width}}' + ''.join(f'{n:>{col}}' for n in names)
    lines = [head, '-' * len(head)]
    lines.extend(
        f'{label:<{width}}' + ''.join(c.rjust(col) for c in cells) for label, cells in rows
    )
    return lines


def _attribute_table(
    summaries: Dict[str, Dict], wording: str, title: str, width: int, cell, label
) -> List[str]:
    """Table lines of one wording: the model names, then one row per attribute.

    Each row is ``label(the first model's figures)`` and ``cell(figures)`` of every model.
    """
    names = list(summaries)
    rows = []
    for attribute in ATTRIBUTES:
        first = summaries[names[0]][wording][attribute] if names else {}
        cells = [cell(summaries[n][wording][attribute]) for n in names]
        rows.append((f'{attribute} ({label(first)})', cells))
    return _table(names, f'{title} ({wording})', width, rows)


def format_contrasts(summaries: Dict[str, Dict], wording: str = 'grammar') -> List[str]:
    """Table lines: one row per attribute, contrast and AP of every model, for one wording."""
    return _attribute_table(
        summaries,
        wording,
        'contrast / AP',
        26,
        lambda fig: f'{_fmt(fig["contrast"])} / {_fmt(fig["ap"])}',
        lambda fig: f'{fig.get("pairs", 0)} pairs',
    )


def format_answer_counts(summaries: Dict[str, Dict], wording: str = 'grammar') -> List[str]:
    """Table lines: per attribute, every model's boxes per prompt and score share on objects."""
    return _attribute_table(
        summaries,
        wording,
        'boxes / on objects',
        32,
        lambda fig: f'{fig.get("answers", math.nan):.1f} / {fig.get("on_objects", math.nan):.2f}',
        lambda fig: f'{fig.get("referents", math.nan):.2f} referents',
    )


def format_answer_shares(summaries: Dict[str, Dict], wording: str = 'grammar') -> List[str]:
    """Table lines: per attribute, where every model's answer score lies.

    The shares on the referents, on the asked class's other objects, on other classes and off
    the objects, then in brackets the share of prompts without a box.
    """

    def cell(fig: Dict[str, float]) -> str:
        on = [fig.get(k, math.nan) for k in ('on_referents', 'on_class_others', 'on_other_classes')]
        off = 1.0 - fig.get('on_objects', math.nan)
        return (
            ' / '.join(f'{v:.2f}' for v in (*on, off)) + f' ({fig.get("unanswered", math.nan):.2f})'
        )

    return _attribute_table(
        summaries,
        wording,
        'score on referents / class others / other classes / off (no box)',
        24,
        cell,
        lambda fig: f'{fig.get("prompts", 0)} prompts',
    )


def format_pair_contrasts(
    summaries: Dict[str, Dict], attribute: str = 'motion', wording: str = 'grammar'
) -> List[str]:
    """Table lines: one row per ordered value pair of ``attribute``, every model's contrast."""
    names = list(summaries)
    by_pair = {n: summaries[n][wording][attribute].get('by_pair', {}) for n in names}
    pairs: Dict[str, int] = {}
    for figures in by_pair.values():
        for key, fig in figures.items():
            pairs.setdefault(key, fig['pairs'])
    rows = [
        (
            f'{key} ({count})',
            [_fmt(by_pair[n].get(key, {}).get('contrast', math.nan)) for n in names],
        )
        for key, count in pairs.items()
    ]
    return _table(names, f'{attribute} by pair ({wording})', 34, rows)


def _fmt(v: float) -> str:
    return '  -  ' if v is None or (isinstance(v, float) and math.isnan(v)) else f'{v:+.2f}'
