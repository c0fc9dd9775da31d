"""A stop signal whose exception is lost still stops the command (t2r_plugin.interruption).

The loss is the real one: :func:`~t2r_plugin.interruption.stop` (the stop signals' handler)
raising inside a weakref callback, where Python prints "Exception ignored" and drops the
exception, as it did for ``t2r synth`` stopped while importlib's module-lock callback ran.
"""

from __future__ import annotations

import signal
import weakref
from pathlib import Path

import pytest

from t2r_plugin.errors import Interrupted
from t2r_plugin.interruption import clear_stop, raise_if_stopped, stop, stop_requested

pytestmark = pytest.mark.filterwarnings('ignore::pytest.PytestUnraisableExceptionWarning')


class _Referent:
    pass


def lose_a_stop(signum: int = signal.SIGINT) -> None:
    """Run :func:`stop` in a weakref callback (its exception is dropped there)."""
    referent = _Referent()
    ref = weakref.ref(referent, lambda _: stop(signum))
    del referent  # the callback runs now; its Interrupted goes to sys.unraisablehook
    assert ref() is None


@pytest.fixture(autouse=True)
def _no_stop_left():
    """No stop recorded before or after, and SIGINT with Python's own handler meanwhile, as in a
    command started from a terminal (a test runner started in the background has it ignored,
    and ``t2r`` leaves an ignored SIGINT ignored)."""
    clear_stop()
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)
    clear_stop()


def test_a_lost_stop_is_recorded_and_raised_again():
    lose_a_stop(signal.SIGTERM)  # this line returns: the exception was lost
    assert stop_requested() == signal.SIGTERM
    with pytest.raises(Interrupted) as err:
        raise_if_stopped()
    assert err.value.signum == signal.SIGTERM and err.value.signame == 'SIGTERM'
    clear_stop()
    raise_if_stopped()  # nothing left


def test_track_stops_at_the_next_item():
    from t2r_plugin.progress import track

    seen = []
    with pytest.raises(Interrupted):
        for item in track(range(5), enabled=False):
            seen.append(item)
            if item == 1:
                lose_a_stop()
    assert seen == [0, 1]


def test_a_lost_stop_keeps_the_outputs_as_they_were(tmp_path):
    from t2r_plugin.io.outputs import atomic_write_text, output_group, replace_dir

    kept = tmp_path / 'kept.txt'
    kept.write_text('before')
    with pytest.raises(Interrupted):
        with replace_dir(tmp_path / 'folder') as staging:
            Path(staging, 'x.txt').write_text('x')
            lose_a_stop()
    clear_stop()
    with pytest.raises(Interrupted):
        with output_group():
            atomic_write_text(kept, 'after')
            lose_a_stop()
    clear_stop()
    with pytest.raises(Interrupted):
        lose_a_stop()
        atomic_write_text(kept, 'after')
    assert kept.read_text() == 'before'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['kept.txt']  # no folder, no temporary


def test_t2r_exits_with_the_stop_status_when_the_stop_was_lost(tmp_path, monkeypatch, capsys):
    """``t2r synth`` whose stop was lost after its last frame: 130, one line, no dataset."""
    import t2r_plugin.datasets.synthetic as synthetic
    from t2r_plugin.cli import main

    generate = synthetic.generate_dataset

    def generate_then_lose_a_stop(*args, **kwargs):
        summary = generate(*args, **kwargs)
        lose_a_stop()
        return summary

    monkeypatch.setattr(synthetic, 'generate_dataset', generate_then_lose_a_stop)
    status = main(['synth', '--out', str(tmp_path / 'synth'), '--frames', '2'])
    err = capsys.readouterr().err
    assert status == 130
    assert err.strip().splitlines()[-1] == 't2r synth: interrupted (SIGINT)'
    assert list(tmp_path.iterdir()) == []
    assert stop_requested() is None  # main forgets it: the next command starts clean
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


def test_t2r_reports_the_stop_when_it_came_back_as_another_error(tmp_path, monkeypatch, capsys):
    """A lost stop followed by another error (as numpy's import turns the interrupt into an
    ImportError): still the stop's status and line, not the error's."""
    import t2r_plugin.datasets.synthetic as synthetic
    from t2r_plugin.cli import main

    def lose_a_stop_then_fail(*args, **kwargs):
        lose_a_stop(signal.SIGTERM)
        raise ValueError('what the interrupted import became')

    monkeypatch.setattr(synthetic, 'generate_dataset', lose_a_stop_then_fail)
    status = main(['synth', '--out', str(tmp_path / 'synth'), '--frames', '2'])
    assert status == 143
    assert capsys.readouterr().err.strip().splitlines()[-1] == 't2r synth: interrupted (SIGTERM)'
    assert list(tmp_path.iterdir()) == []


def test_sigint_raises_the_subclass_not_keyboardinterrupt_itself():
    """CPython marks a Ctrl-C "unhandled" (and ends the process by SIGINT at exit, whatever the
    status chosen) by the exception's exact type: ``t2r``'s handler raises a subclass."""
    from t2r_plugin.interruption import install_stop_handlers

    restore = install_stop_handlers()
    try:
        with pytest.raises(KeyboardInterrupt) as err:
            signal.raise_signal(signal.SIGINT)
            raise AssertionError('the handler did not raise')  # pragma: no cover
    finally:
        restore()
    assert type(err.value) is Interrupted and err.value.signame == 'SIGINT'
    assert stop_requested() == signal.SIGINT


def test_an_ignored_sigint_stays_ignored():
    """``nohup`` / ``cmd &`` in a script start a command with SIGINT ignored: it stays so."""
    from t2r_plugin.interruption import install_stop_handlers

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    restore = install_stop_handlers()
    try:
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is stop
    finally:
        restore()
