"""Contrastive prompt sampling of the synthetic generator (``--prompt-sampling contrastive``):
prompts whose every constraint excludes an object of the class, with their counterfactuals in
the same frame, so that training sees the side / depth / motion words change the answer."""

import dataclasses
import json
import math

import pytest

from t2r_plugin.datasets.synthetic import generate_dataset, synthesize_frame
from t2r_plugin.datasets.synthetic.grammar import (
    DepthSpec,
    GroundingQuery,
    ObjectKinematics,
    SpeedSpec,
    constraints_all_matter,
    counterfactuals,
    referents_of,
)
from t2r_plugin.errors import InvalidInputError

FRAMES = range(150)


def test_counterfactuals_set_one_attribute_to_its_opposite():
    q = GroundingQuery(
        'Car',
        side='left',
        motion='approaching',
        depth=DepthSpec('closer', 0.0, 15.0),
        speed=SpeedSpec('slower', 3.0),
    )
    side, motion, depth, speed = counterfactuals(q)
    assert side == dataclasses.replace(q, side='right')
    assert motion == dataclasses.replace(q, motion='moving_away')
    assert depth.depth == DepthSpec('farther', 15.0, math.inf) and depth.side == 'left'
    assert speed.speed.kind == 'faster' and speed.speed.value == 3.0
    assert counterfactuals(depth)[2].depth == DepthSpec('closer', 0.0, 15.0)
    crossing = GroundingQuery('Cyclist', motion='crossing')
    assert counterfactuals(crossing) == [dataclasses.replace(crossing, motion='stationary')]
    # "between" depths and "about" speeds have no single opposite; class-only queries none
    between = GroundingQuery('Car', depth=DepthSpec('between', 5.0, 15.0))
    assert counterfactuals(between) == []
    assert counterfactuals(GroundingQuery('Car', speed=SpeedSpec('about', 3.0))) == []
    assert counterfactuals(GroundingQuery('Car')) == []


def test_constraints_all_matter():
    left = ObjectKinematics('Car', 10.0, 5.0)
    right = ObjectKinematics('Car', 10.0, -5.0)
    far_left = ObjectKinematics('Car', 30.0, 5.0)
    scene = [left, right, far_left]
    assert constraints_all_matter(GroundingQuery('Car', side='left'), scene)
    # "left" alone takes two cars; "closer than 20 m" then excludes the far one: both matter
    both = GroundingQuery('Car', side='left', depth=DepthSpec('closer', 0.0, 20.0))
    assert referents_of(both, scene) == [0] and constraints_all_matter(both, scene)
    # on a scene without the far car the depth changes nothing
    assert not constraints_all_matter(both, [left, right])
    assert not constraints_all_matter(GroundingQuery('Car', side='left'), [left])
    assert not constraints_all_matter(GroundingQuery('Car'), scene)


def _pairs_and_needed(sampling):
    """(prompts, prompts whose constraints all matter, frames with a counterfactual pair)."""
    total = needed = paired = 0
    for i in FRAMES:
        frame = synthesize_frame(i, seed=3, prompt_sampling=sampling)
        kin = [o.kinematics for o in frame.objects]
        queries = [p.query for p in frame.prompts]
        for p in frame.prompts:
            assert p.referents == referents_of(p.query, kin) and p.referents
            total += 1
            needed += constraints_all_matter(p.query, kin)
        paired += any(c in queries for q in queries for c in counterfactuals(q))
    return total, needed, paired


def test_contrastive_sampling_asks_what_only_the_constraints_answer():
    total_r, needed_r, paired_r = _pairs_and_needed('random')
    total_c, needed_c, paired_c = _pairs_and_needed('contrastive')
    assert total_c >= 0.95 * total_r  # about as many prompts
    # random: about half the prompts can be answered without one of their constraints
    assert needed_r / total_r < 0.6
    assert needed_c / total_c > 0.8
    assert paired_c > 3 * max(paired_r, 1) and paired_c > 0.3 * len(FRAMES)


def test_the_scene_is_the_same_in_both_modes_and_each_mode_is_deterministic():
    for i in (0, 7, 42):
        a = synthesize_frame(i, seed=5, prompt_sampling='random')
        b = synthesize_frame(i, seed=5, prompt_sampling='contrastive')
        c = synthesize_frame(i, seed=5, prompt_sampling='contrastive')
        assert [o.kinematics for o in a.objects] == [o.kinematics for o in b.objects]
        assert [o.size for o in a.objects] == [o.size for o in b.objects]
        assert [p.text for p in b.prompts] == [p.text for p in c.prompts]
        assert (b.points == c.points).all()


def test_generate_dataset_records_the_mode_and_rejects_unknown_ones(tmp_path):
    summary = generate_dataset(str(tmp_path / 'c'), 4, seed=1, prompt_sampling='contrastive')
    assert summary['prompt_sampling'] == 'contrastive'
    manifest = [json.loads(line) for line in open(summary['manifest'])]
    frames = {}
    for item in manifest:
        frames.setdefault(item['frame'], []).append(item['prompt'])
    want = {
        f'{i:05d}': [p.text for p in synthesize_frame(i, 1, prompt_sampling='contrastive').prompts]
        for i in range(4)
    }
    assert frames == want
    with pytest.raises(InvalidInputError, match='prompt_sampling must be one of'):
        generate_dataset(str(tmp_path / 'x'), 2, prompt_sampling='hard')
    with pytest.raises(InvalidInputError, match='prompt_sampling must be one of'):
        synthesize_frame(0, prompt_sampling='hard')


def test_cli_option(tmp_path, capsys):
    from t2r_plugin.cli import main

    out = tmp_path / 'data'
    assert (
        main(['synth', '--out', str(out), '--frames', '3', '--prompt-sampling', 'contrastive']) == 0
    )
    assert json.loads(capsys.readouterr().out)['prompt_sampling'] == 'contrastive'
    with pytest.raises(SystemExit):
        main(['synth', '--out', str(tmp_path / 'y'), '--prompt-sampling', 'hard'])
