"""Prompt tags, side-word rewriting, metre rewriting and the synthetic grammar."""

import math

import pytest

from t2r_plugin.datasets.prompt_tags import (
    constrains_depth,
    constrains_position,
    constrains_speed,
    infer_prompt_tags,
    prompt_constraints,
    rescale_lengths,
    swap_sides,
    validate_tags,
)
from t2r_plugin.datasets.synthetic import synthesize_frame
from t2r_plugin.datasets.synthetic.grammar import (
    DepthSpec,
    GroundingQuery,
    ObjectKinematics,
    SpeedSpec,
    parse_query,
    referents_of,
)
from t2r_plugin.errors import InvalidInputError


@pytest.mark.parametrize(
    'prompt, tags',
    [
        (
            'The car on the left approaching us at about 5 m/s, 10 to 20 m away.',
            ['motion', 'depth', 'velocity'],
        ),
        ('the pedestrian on the right', []),
        ('A cyclist moving away from us faster than 4 m/s.', ['motion', 'velocity']),
        ('the stationary car about 10 meters ahead of us', ['motion', 'depth']),
        ('the vehicle travelling at 18 km/h in the left lane', ['motion', 'velocity']),
        ('the closest pedestrian', ['depth']),
        ('the two people who are walking slowly on the sidewalk', ['motion', 'velocity']),
        ('Find the parked vehicles within 15m on our right side.', ['motion', 'depth']),
        ('the car with a speed of 3 meters per second', ['velocity']),
        ('the cyclist in front of us', []),
        ('the car ten meters away', ['depth']),
        ('a pedestrian a few metres to our left', ['depth']),
        ('the cyclist riding at five metres per second', ['motion', 'velocity']),
        ('someone more than often', []),
    ],
)
def test_infer_prompt_tags_keyword_rule(prompt, tags):
    assert infer_prompt_tags(prompt) == tags


def test_speed_units_are_not_depth():
    assert 'depth' not in infer_prompt_tags('the car at 10 m/s')
    assert 'depth' not in infer_prompt_tags('the car at 10 m / s')
    assert 'depth' in infer_prompt_tags('the car 10 m from us at 10 m/s')


def test_constraint_helpers():
    p = 'the cyclist on the right crossing the road 10 to 15 m away at about 4 m/s'
    cons = prompt_constraints(p)
    assert cons.position and cons.depth and cons.velocity and cons.motion and cons.crossing
    assert constrains_depth(p) and constrains_speed(p) and constrains_position(p)
    q = 'all the pedestrians'
    assert not (constrains_depth(q) or constrains_speed(q) or constrains_position(q))
    assert constrains_position('the car ahead of us') and constrains_position('in our lane')


@pytest.mark.parametrize(
    'prompt, expected',
    [
        ('The car on the left moving to the right.', 'The car on the right moving to the left.'),
        ('Left of the truck, a pedestrian', 'Right of the truck, a pedestrian'),
        (
            'the leftmost cyclist on the right-hand side',
            'the rightmost cyclist on the left-hand side',
        ),
        ('the car turning left at the crossing', 'the car turning right at the crossing'),
        (
            'a pedestrian to the right of the parked car',
            'a pedestrian to the left of the parked car',
        ),
        ('the car circling clockwise', 'the car circling counterclockwise'),
        ('the cyclist ON THE LEFT', 'the cyclist ON THE RIGHT'),
        ('the pedestrian ahead of us, 10 m away', 'the pedestrian ahead of us, 10 m away'),
    ],
)
def test_swap_sides_rewrites(prompt, expected):
    out, ok = swap_sides(prompt)
    assert ok
    assert out == expected
    # Swapping twice restores the prompt (for left/right pairs).
    if 'clockwise' not in prompt:
        assert swap_sides(out) == (prompt, True)


@pytest.mark.parametrize(
    'prompt',
    [
        'the car that left the parking lot',
        'the pedestrian right behind the bus',
        'right now the cyclist is crossing',
        'the car which has left',
    ],
)
def test_swap_sides_refuses_ambiguous(prompt):
    out, ok = swap_sides(prompt)
    assert not ok
    assert out == prompt


@pytest.mark.parametrize(
    'prompt, factor, expected',
    [
        (
            'the car between 10 and 20 m away at about 5 m/s',
            1.05,
            'the car between 10.5 and 21 m away at about 5 m/s',
        ),
        ('pedestrians within 15 meters', 1.1, 'pedestrians within 16.5 meters'),
        ('the cyclist at a distance of 10-20 m', 0.95, 'the cyclist at a distance of 9.5-19 m'),
        ('the car 12m ahead', 1.02, 'the car 12.24m ahead'),
        ('the car faster than 4 m/s', 1.05, 'the car faster than 4 m/s'),
    ],
)
def test_rescale_lengths(prompt, factor, expected):
    assert rescale_lengths(prompt, factor) == expected


def test_rescale_lengths_refuses_unrewritable():
    assert rescale_lengths('the car ten meters away', 1.05) is None
    assert rescale_lengths('the car 30 feet away', 1.05) is None
    with pytest.raises(ValueError):
        rescale_lengths('the car 10 m away', 0.0)


def test_validate_tags():
    assert validate_tags(['velocity', 'motion'], 'x') == ['motion', 'velocity']
    with pytest.raises(InvalidInputError, match='manifest.jsonl:3.*unknown prompt tags'):
        validate_tags(['motion', 'colour'], 'manifest.jsonl:3')
    with pytest.raises(InvalidInputError, match='list of strings'):
        validate_tags('motion', 'm')


def test_query_semantics():
    car_left = ObjectKinematics('Car', 12.0, 4.0, -5.0, 0.0)  # approaching, left
    car_ahead = ObjectKinematics('Car', 30.0, 0.2, 8.0, 0.0)  # moving away, ahead
    ped = ObjectKinematics('Pedestrian', 8.0, -3.0, 0.0, 1.4)  # crossing, right
    assert car_left.side == 'left' and car_left.motion == 'approaching'
    assert car_ahead.side == 'ahead' and car_ahead.motion == 'moving_away'
    assert ped.side == 'right' and ped.motion == 'crossing'
    objs = [car_left, car_ahead, ped]
    assert referents_of(GroundingQuery('Car'), objs) == [0, 1]
    assert referents_of(GroundingQuery('Car', side='left'), objs) == [0]
    assert referents_of(GroundingQuery('Car', depth=DepthSpec('farther', 20.0)), objs) == [1]
    assert referents_of(GroundingQuery('Car', speed=SpeedSpec('about', 5.0)), objs) == [0]
    assert referents_of(GroundingQuery('Car', speed=SpeedSpec('about', 18.0, 'km/h')), objs) == [0]
    assert referents_of(GroundingQuery('Pedestrian', motion='crossing'), objs) == [2]
    # A flip changes the side, not depth, speed or motion.
    flipped = [o.flipped() for o in objs]
    assert [o.side for o in flipped] == ['right', 'ahead', 'left']
    assert [o.motion for o in flipped] == [o.motion for o in objs]
    assert GroundingQuery('Car', side='left').flipped().side == 'right'


def test_parse_query_reads_rewritten_numbers():
    q = parse_query('Find the two cars on the right, between 10.5 and 21 m away.')
    assert q == GroundingQuery('Car', side='right', depth=DepthSpec('between', 10.5, 21.0))
    q = parse_query('the person moving away from us at less than 2 m/s')
    assert q.category == 'Pedestrian' and q.motion == 'moving_away'
    assert q.speed == SpeedSpec('slower', 2.0) and q.depth is None
    assert parse_query('the cyclist beyond 30 m').depth == DepthSpec('farther', 30.0, math.inf)
    with pytest.raises(ValueError):
        parse_query('the truck on the left')


def test_synthetic_prompts_are_exact_and_tagged_by_the_rule():
    """Every generated prompt parses back to its query, its referents are exactly the objects
    that satisfy it, its tags equal the keyword rule, and its flip is rewritable."""
    num = 0
    for index in range(60):
        frame = synthesize_frame(index, seed=5)
        kin = [o.kinematics for o in frame.objects]
        for prompt in frame.prompts:
            num += 1
            assert parse_query(prompt.text) == prompt.query
            assert referents_of(prompt.query, kin) == prompt.referents
            assert len(prompt.referents) >= 1
            assert infer_prompt_tags(prompt.text) == prompt.tags == prompt.query.tags()
            flipped, ok = swap_sides(prompt.text)
            assert ok
            assert parse_query(flipped) == prompt.query.flipped()
            # No object of the class sits on a decision boundary.
            assert all(prompt.query.is_clear(o) for o in kin)
    assert num >= 150
