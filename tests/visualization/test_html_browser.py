"""The interactive page is one self-contained file that a real browser renders offline.

Headless Chromium (Debian's ``chromium``; ``scripts/install_browser.sh``, run by ``.ci/run``,
installs it) opens the page with every host name unresolvable and the background services
off, in a fresh profile; the test reads the console for JavaScript errors, the rendered DOM
for the layers' legend, and the screenshot's pixels for the scene.
"""

import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from t2r_plugin.visualization import scene_page, write_html
from t2r_plugin.visualization.html import LAYER_COLOURS

CHROMIUM = shutil.which('chromium') or shutil.which('chromium-browser')
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None,
    reason='headless Chromium is not installed and could not be: run scripts/install_browser.sh '
    "(apt-get install chromium, as .ci/run does); it needs root or sudo and Debian's packages",
)
FLAGS = (
    '--headless',
    '--no-sandbox',
    '--disable-gpu',
    '--enable-unsafe-swiftshader',  # software WebGL for plotly's 3D scene
    '--disable-quic',
    '--no-first-run',
    '--disable-background-networking',
    '--disable-component-update',
    '--disable-sync',
    '--host-resolver-rules=MAP * ~NOTFOUND',  # no host name resolves: the network is off
    '--enable-logging=stderr',
    '--v=0',
    '--window-size=1280,800',
    '--virtual-time-budget=10000',
)


def open_page(page, tmp_path):
    """Open ``page`` in headless Chromium: (screenshot RGB array, DOM text, JS errors)."""
    shot = tmp_path / 'shot.png'
    proc = subprocess.run(
        [CHROMIUM, *FLAGS, f'--user-data-dir={tmp_path / "profile"}', f'--screenshot={shot}',
         '--dump-dom', page.as_uri()],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    console = re.findall(r'INFO:CONSOLE[^\]]*\] "(.*)", source:', proc.stderr)
    errors = [m for m in console if m.startswith('Uncaught') or re.search(r'\b\w*Error\b:', m)]
    with Image.open(shot) as img:
        pixels = np.asarray(img.convert('RGB'))
    return pixels, proc.stdout, errors


def frame():
    rng = np.random.default_rng(0)
    points = np.zeros((400, 7), np.float32)
    points[:, 0] = rng.uniform(2, 50, 400)
    points[:, 1] = rng.uniform(-20, 20, 400)
    points[:, 2] = rng.uniform(-2, 1, 400)
    points[:, 3] = rng.uniform(-10, 10, 400)
    points[:, 5] = rng.normal(0, 4, 400)
    car = np.array([18.0, 4.0, -1.2, 4.2, 1.8, 1.6, 0.2])
    inside = np.c_[rng.uniform(16.5, 19.5, 30), rng.uniform(3.5, 4.5, 30), rng.uniform(-1, 0, 30)]
    points[:30, :3] = inside
    points[:30, 5] = -3.0  # an approaching car
    results = [
        dict(prompt='the car approaching on the left', bboxes_3d=[car], scores_3d=[0.87],
             labels_3d=[2], gt_bboxes_3d=[car], gt_labels_3d=[2]),
        dict(prompt='the cyclist ahead', bboxes_3d=[[30.0, -2.0, -1.2, 1.8, 0.6, 1.7, 0.0]],
             scores_3d=[0.41], labels_3d=[1]),
        dict(prompt='the truck behind us', bboxes_3d=[], scores_3d=[], labels_3d=[]),
    ]  # fmt: skip
    return points, results


def test_page_layers_and_hover_texts():
    points, results = frame()
    fig = scene_page(points, results, title='frame 00042')
    names = [t.name for t in fig.data if t.showlegend is not False]
    assert names[0] == 'points (400)'
    assert names[1].startswith('1: the car approaching on the left (1 boxes)')
    assert names[2] == '1: referents (1)'  # the prompt's ground truth: what it refers to
    assert names[3].startswith('2: the cyclist ahead (1 boxes)')
    assert names[4].startswith('3: the truck behind us (0 boxes)')  # found nothing: still a layer
    # the legend toggles each prompt's wireframe and centre markers together
    car_traces = [t for t in fig.data if t.legendgroup == 'prompt0']
    assert len(car_traces) == 2
    hover = car_traces[1].hovertext[0]
    assert 'Car</b> score 0.87' in hover
    assert 'range 18.4 m, 30 points' in hover
    assert 'radial speed -3.0 m/s' in hover
    assert 'v_r_comp' in fig.data[0].hovertext[0] and 'RCS' in fig.data[0].hovertext[0]
    assert fig.data[0].marker.colorbar.title.text == 'v_r compensated (m/s)'


def test_page_names_each_prompts_referents_and_the_frames_other_objects():
    points, results = frame()
    car = results[0]['gt_bboxes_3d'][0]
    cyclist = [30.0, -2.0, -1.2, 1.8, 0.6, 1.7, 0.0]
    pedestrian = [12.0, -6.0, -1.0, 0.8, 0.6, 1.8, 0.0]
    results[1] = dict(results[1], gt_bboxes_3d=[cyclist], gt_labels_3d=[1])
    # the frame's objects (a label file's): the two referents and one object no prompt means
    objects = dict(bboxes_3d=[car, cyclist, pedestrian], labels_3d=[2, 1, 0])
    fig = scene_page(points, results, objects=objects)
    names = [t.name for t in fig.data if t.showlegend is not False]
    assert [n for n in names if 'referents' in n] == ['1: referents (1)', '2: referents (1)']
    assert 'other objects (1)' in names
    assert not [n for n in names if 'ground truth' in n]
    (other,) = [t for t in fig.data if t.legendgroup == 'objects' and t.mode == 'markers']
    assert len(other.x) == 1 and other.x[0] == pytest.approx(12.0)
    assert 'other object' in other.hovertext[0] and 'Pedestrian' in other.hovertext[0]

    # no prompt names its referents (t2r infer --labels): the objects of the frame, once
    plain = [dict(r) for r in results]
    for r in plain:
        r.pop('gt_bboxes_3d', None)
        r.pop('gt_labels_3d', None)
    names = [t.name for t in scene_page(points, plain, objects=objects).data]
    assert names.count('objects of the frame (3)') == 1
    # a detector without prompts: its result's boxes to compare with are the ground truth
    lone = dict(prompt=None, bboxes_3d=[car], scores_3d=[0.9], labels_3d=[2],
                gt_bboxes_3d=[car], gt_labels_3d=[2])  # fmt: skip
    names = [t.name for t in scene_page(points, [lone]).data if t.showlegend is not False]
    assert names[1].startswith('1: (no prompt) (1 boxes)') and names[2] == '1: ground truth (1)'


def test_page_is_self_contained(tmp_path):
    points, results = frame()
    page = tmp_path / 'frame.html'
    assert write_html(str(page), points, results) == str(page)
    text = page.read_text(encoding='utf-8')
    assert not re.search(r'<script[^>]+src=', text)  # plotly.js is inside, nothing to fetch
    assert not re.search(r'<link[^>]+href=["\']https?:', text)
    assert 'Plotly.newPlot' in text and len(text) > 1_000_000
    assert [p.name for p in tmp_path.iterdir()] == ['frame.html']  # no temporary file left


@pytest.mark.slow
@needs_chromium
def test_chromium_renders_the_page_offline(tmp_path):
    points, results = frame()
    page = tmp_path / 'frame.html'
    write_html(str(page), points, results, title='frame 00042')
    pixels, dom, errors = open_page(page, tmp_path)
    assert errors == []
    assert 'plot-container' in dom and 'gl-container' in dom  # plotly drew a WebGL scene
    for res in results:
        assert res['prompt'] in dom  # one legend entry per prompt layer
    # the screenshot shows the scene: many distinct colours, the first layer's box colour,
    # red and blue points, and a background that covers far from everything
    assert pixels.shape == (800, 1280, 3)
    not_white = (pixels.astype(int).sum(-1) < 720).mean()
    assert not_white > 0.2
    orange = [int(LAYER_COLOURS[0][i : i + 2], 16) for i in (1, 3, 5)]
    assert (np.abs(pixels.astype(int) - orange).sum(-1) < 60).sum() > 30
    red = (pixels[..., 0] > 150) & (pixels[..., 2] < 100) & (pixels[..., 1] < 100)
    blue = (pixels[..., 2] > 150) & (pixels[..., 0] < 100)
    assert red.sum() > 20 and blue.sum() > 20
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 500


@pytest.mark.slow
@needs_chromium
def test_the_error_check_sees_javascript_errors(tmp_path):
    page = tmp_path / 'broken.html'
    page.write_text('<html><body><p>x</p><script>throw new TypeError("boom")</script></body>')
    pixels, dom, errors = open_page(page, tmp_path)
    assert errors == ['Uncaught TypeError: boom']
    assert (pixels.astype(int).sum(-1) < 720).mean() < 0.05  # and an empty page looks empty


def test_page_labels_keep_quotes_and_a_long_first_word():
    points, results = frame()
    long_word = 'Supercalifragilisticexpialidociouslylongnamedvehicle'  # 52 characters
    results = [
        dict(results[0], prompt='the "red" car & <b>its</b> driver'),
        dict(results[1], prompt=f'{long_word} on the left'),
    ]
    fig = scene_page(points, results, title='the "frame"')
    names = [t.name for t in fig.data if t.showlegend is not False]
    # quotes as typed (plotly shows &quot; literally), markup characters as entities
    assert names[1].startswith('1: the "red" car &amp; &lt;b&gt;its&lt;/b&gt; driver (1 boxes)')
    assert fig.layout.title.text == 'the "frame"'
    # a first word longer than the legend's 48 characters is cut, not dropped
    assert names[3].startswith(f'2: {long_word[:44]} ... (1 boxes)'), names[3]
    hover = [t for t in fig.data if t.legendgroup == 'prompt1'][1].hovertext[0]
    assert hover.startswith(long_word)
