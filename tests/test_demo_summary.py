"""The closing text of ``t2r demo`` about its left / right picture pair: which frame is drawn
and which were skipped (``format_summary``; the pair itself: tests/test_demo.py)."""

from t2r_plugin.demo import format_summary


def _summary(left_share, skipped):
    return dict(
        seconds=1.0,
        frames=20,
        iterations=6,
        out='/o',
        data_root='/o/data',
        pictures=[],
        models={'t-radarnet': dict(checkpoint='/o/c.pth', metrics={})},
        side_pair=dict(
            frame='00012',
            prompts=['the cyclist on the left', 'the cyclist on the right'],
            pictures=['/o/l.png', '/o/r.png'],
            left_share=left_share,
            skipped_frames=skipped,
        ),
    )


def test_an_answered_pair_lists_the_frames_skipped_before_it():
    text = format_summary(_summary(dict(left=1.0, right=0.0), ['00009']))
    assert '"the cyclist on the left": 1.00, "the cyclist on the right": 0.00' in text
    assert 'no answer to one of its prompts, skipped: 00009' in text
    assert 'the first is drawn' not in text
    assert 'skipped' not in format_summary(_summary(dict(left=1.0, right=0.0), []))


def test_an_unanswered_pair_says_no_frame_was_answered_and_the_first_is_drawn():
    text = format_summary(_summary(dict(left=None, right=0.0), ['00016', '00017']))
    assert '"the cyclist on the left": no answer' in text
    assert 'no frame with a pair is answered under both prompts (tried also 00016, 00017)' in text
    assert 'skipped' not in text
