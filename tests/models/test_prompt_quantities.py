"""prompt_quantities: the lengths and speeds a prompt names, with units and contexts."""

import pytest

from t2r_plugin.models.text_fusion.quantities import prompt_quantities


def values(prompt):
    return [(q.value, q.kind) for q in prompt_quantities(prompt)]


@pytest.mark.parametrize(
    'prompt, expected',
    [
        ('the cars between 5 and 15 m away', [(5.0, 'length'), (15.0, 'length')]),
        ('Spot cyclists roughly 5-15 m in front', [(5.0, 'length'), (15.0, 'length')]),
        ('The cars at a range of 25 to 40 meters', [(25.0, 'length'), (40.0, 'length')]),
        ('pedestrians within ten metres', [(10.0, 'length')]),
        ('cars faster than 18 km/h', [(5.0, 'speed')]),
        ('cyclists going over 3 m/s', [(3.0, 'speed')]),
        ('a car at 5 meters per second', [(5.0, 'speed')]),
        ('a car at 36 kilometres per hour', [(10.0, 'speed')]),
        ('cars at 10 mph', [(4.4704, 'speed')]),
        ('the 2 cars on the left', []),  # a count, no unit
        ('', []),
        ('Ünïcode café 7 m ahead 🚗', [(7.0, 'length')]),
    ],
)
def test_values_kinds_and_units(prompt, expected):
    got = values(prompt)
    assert len(got) == len(expected)
    for (v, k), (ev, ek) in zip(got, expected, strict=True):
        assert k == ek and v == pytest.approx(ev, rel=1e-4)


def test_contexts_say_which_bound_a_number_is():
    low, high = prompt_quantities('the cars between 5 and 15 m away')
    assert (low.rank, low.count, high.rank, high.count) == (0, 2, 1, 2)
    assert 'prev=between' in low.context and 'prev=and' in high.context
    assert 'next=away' in high.context
    # the same words at other values: the same contexts
    other = prompt_quantities('the cars between 10 and 20 m away')
    assert [q.context for q in other] == [low.context, high.context]
    (closer,) = prompt_quantities('closer than 15 m')
    (farther,) = prompt_quantities('farther than 15 m')
    assert closer.context != farther.context and closer.value == farther.value


def test_at_most_max_quantities_of_a_long_prompt():
    prompt = ' '.join(f'{i} m' for i in range(1, 40))
    assert len(prompt_quantities(prompt, max_quantities=4)) == 4
    assert len(prompt_quantities(prompt * 50)) == 4
