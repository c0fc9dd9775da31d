"""Data loss: the ground truth is never overwritten, outputs are replaced whole or not at all,
and output paths are checked before the work."""

import json
import os
from pathlib import Path

import pytest

from t2r_plugin.cli import main
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.evaluation.metrics import Talk2RadarMetric

from .probe_helpers import metric_samples

CAR = 'Car 0.00 0 -1.57 100.0 200.0 300.0 400.0 1.50 1.80 4.00 1.0 1.6 12.0 -1.57'


def _fingerprint(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob('*') if p.is_file()}


def _metric(ann, **dirs):
    metric = Talk2RadarMetric(ann_file=ann, label_file_names='prompt_id', **dirs)
    metric.dataset_meta = dict(classes=['Pedestrian', 'Cyclist', 'Car'])
    return metric


def test_metric_never_writes_into_the_ground_truth(synthetic_set_copy, tmp_path):
    ann = synthetic_set_copy.infos['val']
    label_2 = Path(synthetic_set_copy.frame_dir('label_2'))
    before = _fingerprint(Path(synthetic_set_copy.root))
    cases = {
        'equal': dict(pred_label_dir=str(label_2)),
        'inside': dict(pred_label_dir=str(label_2 / 'predictions')),
        'containing': dict(pred_label_dir=str(label_2.parent)),
        'dataset root': dict(pred_label_dir=synthetic_set_copy.root),
        'gt_label_dir equal': dict(gt_label_dir=str(label_2)),
        'through a link': dict(pred_label_dir=str(tmp_path / 'link')),
    }
    (tmp_path / 'link').symlink_to(label_2)
    for name, dirs in cases.items():
        metric = _metric(ann, **dirs)
        with pytest.raises(InvalidInputError, match='the ground-truth folder') as err:
            metric.process({}, metric_samples([0]))  # refused before any work
        assert 'label_2' in str(err.value), name
    # the two outputs must not share a folder either
    shared = str(tmp_path / 'out')
    with pytest.raises(InvalidInputError, match='pred_label_dir .* is gt_label_dir'):
        _metric(ann, pred_label_dir=shared, gt_label_dir=shared).process({}, metric_samples([0]))
    assert _fingerprint(Path(synthetic_set_copy.root)) == before
    # a folder of its own works and holds one file per sample
    metric = _metric(ann, pred_label_dir=str(tmp_path / 'pred'), gt_label_dir=str(tmp_path / 'gt'))
    metric.process({}, metric_samples([0, 1, 2]))
    metric.compute_metrics(metric.results)
    assert len(os.listdir(tmp_path / 'pred')) == len(os.listdir(tmp_path / 'gt')) == 3


def test_synth_replaces_a_dataset_whole_or_refuses(tmp_path, capsys):
    out = tmp_path / 'synth'
    assert main(['synth', '--out', str(out), '--frames', '4', '--seed', '1']) == 0
    first = _fingerprint(out)
    capsys.readouterr()
    # a non-empty folder without --overwrite: refused, untouched
    assert main(['synth', '--out', str(out), '--frames', '3', '--seed', '2']) == 2
    assert 'folder is not empty' in capsys.readouterr().err
    assert _fingerprint(out) == first
    # --overwrite replaces it as a whole: nothing of the old set is left
    (out / 'stray.txt').write_text('an earlier file\n')
    assert main(['synth', '--out', str(out), '--frames', '3', '--seed', '2', '--overwrite']) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['out_dir'] == str(out) and summary['frames'] == 3
    assert not (out / 'stray.txt').exists()
    again = tmp_path / 'again'
    assert main(['synth', '--out', str(again), '--frames', '3', '--seed', '2']) == 0
    assert _fingerprint(out) == _fingerprint(again)
    assert sorted(os.listdir(tmp_path)) == ['again', 'synth']  # no temporary folder left
    # --overwrite never replaces a folder that is not a dataset
    home = tmp_path / 'home'
    home.mkdir()
    (home / 'notes.txt').write_text('mine\n')
    assert main(['synth', '--out', str(home), '--frames', '3', '--overwrite']) == 2
    assert (home / 'notes.txt').read_text() == 'mine\n'


def test_eval_checks_its_json_path_first_and_writes_it_atomically(tmp_path, capsys):
    gt, pred = tmp_path / 'gt', tmp_path / 'pred'
    for folder in (gt, pred):
        folder.mkdir()
        (folder / '00001.txt').write_text(CAR + (' 0.9' if folder == pred else '') + '\n')
    (tmp_path / 'a_file').write_text('x')
    (tmp_path / 'a_folder').mkdir()
    base = ['eval', '--gt-labels', str(gt), '--pred-labels', str(pred), '--json']
    for bad, problem in (
        (tmp_path / 'missing' / 'out.json', 'does not exist'),
        (tmp_path / 'a_file' / 'out.json', 'is not a folder'),
        (tmp_path / 'a_folder', 'is a folder'),
    ):
        assert main(base + [str(bad)]) == 2
        captured = capsys.readouterr()
        assert problem in captured.err and str(bad) in captured.err
        assert 'Entire annotated area' not in captured.out  # refused before the evaluation
    out = tmp_path / 'figures.json'
    out.write_text('{"previous": 1}\n')
    (pred / '00001.txt').write_text('Car 1 2\n')  # the evaluation fails
    assert main(base + [str(out)]) == 2
    assert json.loads(out.read_text()) == {'previous': 1}
    (pred / '00001.txt').write_text(CAR + ' 0.9\n')
    assert main(base + [str(out)]) == 0
    assert json.loads(out.read_text())['num_frames'] == 1
    assert sorted(os.listdir(tmp_path)) == ['a_file', 'a_folder', 'figures.json', 'gt', 'pred']


def test_infer_checks_its_output_paths_before_the_model(
    demo_config, checkpoints, radar_frame, tmp_path, capsys
):
    (tmp_path / 'a_file').write_text('x')
    base = ['infer', demo_config, checkpoints['full'], '--points', radar_frame['points']]
    base += ['--prompt', 'the car', '--prompt', 'the cyclist']
    for option, bad in (
        ('--json', tmp_path / 'missing' / 'r.json'),
        ('--json', tmp_path / 'a_file' / 'r.json'),
        ('--show', tmp_path / 'missing' / 'pic'),
        ('--show', tmp_path / 'pic.jpg'),
    ):
        assert main(base + [option, str(bad)]) == 2
        captured = capsys.readouterr()
        assert str(bad) in captured.err and captured.err.count('\n') == 1, captured.err
        assert 'boxes' not in captured.out  # nothing was run
    # both pictures are written where it says: --show pic writes pic.png and pic_1.png
    assert main(base + ['--show', str(tmp_path / 'pic'), '--json', str(tmp_path / 'r.json')]) == 0
    out = capsys.readouterr().out
    for name in ('pic.png', 'pic_1.png'):
        assert f'picture: {tmp_path / name}' in out
        assert (tmp_path / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert len(json.loads((tmp_path / 'r.json').read_text())) == 2


def test_atomic_outputs_get_the_modes_open_and_mkdir_would_give(tmp_path):
    """tempfile makes 0600 files and 0700 folders; outputs must not turn private (or public)."""
    from t2r_plugin.io.outputs import atomic_write_text, replace_dir

    old_mask = os.umask(0o027)
    try:
        new = tmp_path / 'new.txt'
        atomic_write_text(new, 'a')
        assert new.stat().st_mode & 0o777 == 0o640
        kept = tmp_path / 'kept.txt'
        kept.write_text('old')
        kept.chmod(0o604)
        atomic_write_text(kept, 'b')
        assert kept.stat().st_mode & 0o777 == 0o604 and kept.read_text() == 'b'
        with replace_dir(tmp_path / 'folder') as staging:
            Path(staging, 'x.txt').write_text('x')
        assert (tmp_path / 'folder').stat().st_mode & 0o777 == 0o750
    finally:
        os.umask(old_mask)


def _interrupted_right_after(monkeypatch, module, name):
    """``module.name`` (a tempfile maker) sends this process SIGTERM as soon as it has made its
    file or folder, and SIGTERM raises :class:`Interrupted` (as in ``t2r``): the signal comes
    at the worst moment, before the caller has the name to clean up."""
    import signal

    from t2r_plugin.errors import Interrupted

    make = getattr(module, name)

    def made_then_signalled(*args, **kwargs):
        made = make(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)
        return made

    def stop(signum, frame):
        raise Interrupted(signum)

    monkeypatch.setattr(module, name, made_then_signalled)
    previous = signal.signal(signal.SIGTERM, stop)
    return lambda: signal.signal(signal.SIGTERM, previous)


@pytest.mark.parametrize('writer', ['replace_dir', 'atomic_write', 'write_label_folder'])
def test_a_signal_right_after_a_temporary_is_made_leaves_nothing_behind(
    writer, tmp_path, monkeypatch
):
    import tempfile

    from t2r_plugin.errors import Interrupted
    from t2r_plugin.evaluation.functional.label_dirs import write_label_folder
    from t2r_plugin.io.outputs import atomic_write_text, replace_dir

    target = tmp_path / 'out'
    maker = 'mkstemp' if writer == 'atomic_write' else 'mkdtemp'
    restore = _interrupted_right_after(monkeypatch, tempfile, maker)
    try:
        with pytest.raises(Interrupted):
            if writer == 'replace_dir':
                with replace_dir(target) as staging:
                    Path(staging, 'x.txt').write_text('x')
            elif writer == 'atomic_write':
                atomic_write_text(target, 'new')
            else:
                write_label_folder(str(target), {'00001': 'Car 0 0 0'})
    finally:
        restore()
    # the labels' folder itself is made first (as mkdir would); nothing temporary is left
    left = sorted(p.name for p in tmp_path.rglob('*'))
    assert left == (['out'] if writer == 'write_label_folder' else []), left


def test_signals_held_hold_a_signal_back_while_other_threads_run():
    """A process-directed signal goes to any thread that does not block it; the block must
    still not be interrupted, and the signal must arrive when it ends."""
    import signal
    import threading
    import time

    from t2r_plugin.errors import Interrupted
    from t2r_plugin.interruption import signals_held

    def stop(signum, frame):
        raise Interrupted(signum)

    done = threading.Event()

    def busy() -> None:  # a running thread that does not block the signal
        while not done.is_set():
            sum(range(1000))

    threading.Thread(target=busy, daemon=True).start()
    previous = signal.signal(signal.SIGTERM, stop)
    reached = []
    try:
        with pytest.raises(Interrupted):
            with signals_held():
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(50):  # time in which Python would run the handler
                    reached.append(1)
                    time.sleep(0.002)
        assert len(reached) == 50
        assert signal.getsignal(signal.SIGTERM) is stop  # the handler is back
    finally:
        signal.signal(signal.SIGTERM, previous)
        done.set()
