"""The counterfactual prompt-following figures on hand-made scenes and answers."""

import math

import numpy as np
import pytest

from t2r_plugin.datasets.synthetic.grammar import ObjectKinematics, parse_query
from t2r_plugin.evaluation.functional.prompt_following import (
    PromptAnswer,
    answer_satisfies,
    contrast,
    counterfactual_prompts,
    format_answer_shares,
    referent_ap,
    summarize,
)


def test_contrast_is_zero_for_a_text_blind_model_and_one_for_a_perfect_one():
    rng = np.random.default_rng(0)
    blind = []
    for _ in range(5):
        scores = rng.uniform(0.1, 1, 4)
        sat = rng.random(4) < 0.5
        blind.append((scores, sat))
    # text-blind: the same answers under both prompts
    assert contrast(blind, blind) == pytest.approx(0.0, abs=1e-12)
    asked = [(np.array([0.9, 0.4]), np.array([True, True]))]
    opposite = [(np.array([0.8]), np.array([False]))]
    assert contrast(asked, opposite) == pytest.approx(1.0)
    # pooled over frames: numerators and denominators summed before the division
    asked = [(np.array([1.0]), np.array([True])), (np.array([3.0]), np.array([False]))]
    opposite = [(np.array([1.0]), np.array([False])), (np.array([1.0]), np.array([False]))]
    assert contrast(asked, opposite) == pytest.approx(0.25)
    assert math.isnan(contrast([(np.zeros(0), np.zeros(0, bool))], opposite))


def scene():
    return [
        ObjectKinematics('Car', 10.0, 6.0, vx=-5.0),  # left, near, approaching, fast
        ObjectKinematics('Car', 30.0, -6.0),  # right, far, stationary, slow
        ObjectKinematics('Pedestrian', 12.0, -8.0, vy=1.2),  # right, crossing
    ]


def test_answer_satisfies_reads_place_from_the_box_and_motion_from_the_object():
    objects = scene()
    centers = np.array([[10.5, 6.2], [30.0, -5.5], [20.0, 0.0]])
    labels = np.array([2, 2, 0])
    assert answer_satisfies('side', 'left', centers, labels, objects).tolist() == [1, 0, 0]
    assert answer_satisfies('depth', 'far', centers, labels, objects).tolist() == [0, 1, 0]
    assert answer_satisfies('motion', 'approaching', centers, labels, objects).tolist() == [1, 0, 0]
    # the third answer matches no object: no motion, no speed
    assert answer_satisfies('motion', 'stationary', centers, labels, objects).tolist() == [0, 1, 0]
    assert answer_satisfies('speed', 'fast', centers, labels, objects).tolist() == [1, 0, 0]
    assert answer_satisfies('class', 'Pedestrian', centers, labels, objects).tolist() == [0, 0, 1]


def test_counterfactual_prompts_ask_both_values_in_both_wordings():
    pairs = counterfactual_prompts(scene(), np.random.default_rng(0))
    side = [p for p in pairs.prompts if p.attribute == 'side' and p.category == 'Car']
    assert {(p.value, p.wording) for p in side} == {
        ('left', 'grammar'),
        ('right', 'grammar'),
        ('left', 'paraphrase'),
        ('right', 'paraphrase'),
    }
    for p in side:
        assert p.referents == ([0] if p.value == 'left' else [1])
        if p.wording == 'grammar':
            assert parse_query(p.text).side == p.value
    # one pedestrian: no pair of its own; two classes: a class pair
    assert not [p for p in pairs.prompts if p.category == 'Pedestrian' and p.attribute != 'class']
    assert {p.value for p in pairs.prompts if p.attribute == 'class'} == {'Car', 'Pedestrian'}


def test_summarize_scores_text_blind_and_perfect_answers():
    objects = scene()
    pairs = counterfactual_prompts(objects, np.random.default_rng(0)).prompts

    def answers(perfect: bool):
        out = []
        for p in pairs:
            chosen = p.referents if perfect else [0, 1, 2]
            centers = np.array([[objects[i].x, objects[i].y] for i in chosen])
            labels = np.array(
                [['Pedestrian', 'Cyclist', 'Car'].index(objects[i].category) for i in chosen]
            )
            out.append(PromptAnswer(0, p, centers, np.full(len(chosen), 0.8), labels))
        return out

    blind = summarize(answers(False), {0: objects})
    perfect = summarize(answers(True), {0: objects})
    for attribute in ('side', 'depth', 'motion', 'speed', 'class'):
        for wording in ('grammar', 'paraphrase'):
            assert blind[wording][attribute]['contrast'] == pytest.approx(0.0, abs=1e-12)
            assert perfect[wording][attribute]['contrast'] == pytest.approx(1.0)
            assert perfect[wording][attribute]['ap'] == pytest.approx(1.0)
            assert blind[wording][attribute]['ap'] < 1.0
            assert perfect[wording][attribute]['pairs'] >= 1
            # every box on an object; the perfect answer has as many boxes as referents
            for summary in (blind, perfect):
                assert summary[wording][attribute]['on_objects'] == pytest.approx(1.0)
            fig = perfect[wording][attribute]
            assert fig['answers'] == pytest.approx(fig['referents'])
            assert fig['on_referents'] == pytest.approx(1.0) and fig['unanswered'] == 0.0
            shares = [blind[wording][attribute][k] for k in ('on_referents', 'on_class_others')]
            assert sum(shares) + blind[wording][attribute]['on_other_classes'] == pytest.approx(1)
            assert blind[wording][attribute]['answers'] == pytest.approx(3.0)
            # by ordered value pair: the same figures, one per pair, its instances counted
            by_pair = perfect[wording][attribute]['by_pair']
            assert sum(v['pairs'] for v in by_pair.values()) == 2 * fig['pairs']
            assert all(v['contrast'] == pytest.approx(1.0) for v in by_pair.values())
            assert all(
                v['contrast'] == pytest.approx(0.0, abs=1e-12)
                for v in blind[wording][attribute]['by_pair'].values()
            )
            assert set(by_pair) == set(blind[wording][attribute]['by_pair'])
    # a box far from every object carries its score off the objects
    far = [
        PromptAnswer(
            0,
            p,
            np.array([[30.0, 30.0], [objects[0].x, objects[0].y]]),
            np.array([0.25, 0.75]),
            np.array([2, 2]),
        )
        for p in pairs
    ]
    assert summarize(far, {0: objects})['grammar']['side']['on_objects'] == pytest.approx(0.75)


def test_answer_shares_split_the_score_by_what_each_box_lies_on():
    """Score on the referent, on the class's other object, on another class, off the objects;
    a prompt without a box counts among the unanswered and in no share."""
    objects = scene()
    pairs = counterfactual_prompts(objects, np.random.default_rng(0)).prompts
    left, right = (
        next(p for p in pairs if p.attribute == 'side' and p.value == v and p.wording == 'grammar')
        for v in ('left', 'right')
    )
    assert left.referents == [0] and right.referents == [1]
    boxes = np.array([[10.0, 6.0], [30.5, -6.0], [12.0, -7.5], [20.0, 20.0]])  # car 0, car 1, ped
    answered = PromptAnswer(0, left, boxes, np.array([0.4, 0.3, 0.2, 0.1]), np.array([2, 2, 2, 2]))
    silent = PromptAnswer(0, right, np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=int))
    fig = summarize([answered, silent], {0: objects})['grammar']['side']
    assert fig['on_referents'] == pytest.approx(0.4)
    assert fig['on_class_others'] == pytest.approx(0.3)
    assert fig['on_other_classes'] == pytest.approx(0.2)
    assert fig['on_objects'] == pytest.approx(0.9)
    assert fig['unanswered'] == pytest.approx(0.5)
    assert fig['answers'] == pytest.approx(2.0)
    # an attribute without prompts has no shares
    depth = summarize([answered, silent], {0: objects})['grammar']['depth']
    assert all(math.isnan(depth[k]) for k in ('on_referents', 'unanswered', 'on_objects'))
    # the same boxes under the right-hand prompt: its referent is the second car
    swapped = PromptAnswer(0, right, boxes, answered.scores, answered.labels)
    fig = summarize([answered, swapped], {0: objects})['grammar']['side']
    assert fig['on_referents'] == pytest.approx(0.35)
    assert fig['on_class_others'] == pytest.approx(0.35)
    assert fig['unanswered'] == 0.0
    lines = format_answer_shares({'m': summarize([answered, silent], {0: objects})})
    assert 'side (2 prompts)' in lines[2] and '0.40 / 0.30 / 0.20 / 0.10 (0.50)' in lines[2]


def test_referent_ap_counts_wrong_class_and_far_answers_as_false_positives():
    refs = [np.array([[10.0, 0.0]])]
    assert referent_ap([(np.array([[10.5, 0.0]]), np.array([0.9]), np.array([2]))], refs, [2]) == 1
    # a better-scored answer of the wrong class first: precision 1/2 at full recall
    preds = [(np.array([[10.0, 0.0], [10.2, 0.0]]), np.array([0.9, 0.5]), np.array([0, 2]))]
    assert referent_ap(preds, refs, [2]) == pytest.approx(0.5)
    assert referent_ap([(np.array([[20.0, 0.0]]), np.array([0.9]), np.array([2]))], refs, [2]) == 0
