"""Interactive 3D pages of a frame's answers: one self-contained HTML file (plotly).

The page holds plotly.js itself (no network needed to open it, nothing fetched): the point
cloud coloured by compensated radial velocity (radar) or height (a multi-sensor frame's LiDAR
cloud beside it in grey, a layer of its own), and each prompt's boxes as a layer of its own
that the legend turns on and off. Hovering a box shows its class, score,
range and radial speed (the median compensated radial velocity of the radar points inside it);
hovering a point shows its values.
"""

from __future__ import annotations

import html as html_text
import os
from typing import Dict, List, Optional, Sequence

import numpy as np

from t2r_plugin.io.outputs import atomic_write_text
from t2r_plugin.visualization.bev import LIDAR_COLOUR, VELOCITY_DIM, point_colour_scale
from t2r_plugin.visualization.boxes import (
    GT_COLOUR,
    OTHER_COLOUR,
    as_boxes,
    box_points,
    class_name,
)
from t2r_plugin.visualization.camera import BOX_EDGES, FRONT_DIAGONALS

#: One colour per prompt layer: none is red or blue (the points' scale), green (the referents)
#: or grey (the other objects).
LAYER_COLOURS = ('#ff7f0e', '#9467bd', '#8c564b', '#e377c2', '#17becf', '#bcbd22', '#e6ab02')
#: Point columns of VoD radar files, for the points' hover text.
_RADAR_NAMES = ('x', 'y', 'z', 'RCS', 'v_r', 'v_r_comp', 'time')


def plotly_text(text: str) -> str:
    """``text`` safe in a plotly label: ``&``, ``<`` and ``>`` as entities, quotes as they are.

    Plotly reads labels as a small HTML subset and decodes ``&amp;`` / ``&lt;`` / ``&gt;``
    but shows ``&quot;`` literally, so quotes are left alone (they open no markup there).
    """
    return html_text.escape(text, quote=False)


def shorten(text: str, width: int) -> str:
    """``text`` in at most ``width`` characters, cut at a word boundary with `` ...``.

    Unlike ``textwrap.shorten``, a first word longer than ``width`` is cut inside the word
    rather than dropped (which left only the placeholder).
    """
    text = ' '.join(text.split())
    if len(text) <= width:
        return text
    room = width - 4
    cut = text.rfind(' ', 0, room + 1)
    return (text[:cut] if cut > 0 else text[:room]) + ' ...'


def _speed(value: float) -> str:
    return f'{value:+.1f} m/s' if np.isfinite(value) else 'n/a'


def _box_trace(go, boxes, texts: List[str], colour: str, name: str, group: str, dash: str):
    """One Scatter3d of box wireframes (edges and front diagonals), NaN-separated."""
    corners = boxes.corners.cpu().numpy()  # (N, 8, 3)
    pairs = np.concatenate([BOX_EDGES, FRONT_DIAGONALS])
    xs, ys, zs, hover = [], [], [], []
    for corner, text in zip(corners, texts):
        if not np.isfinite(corner).all():
            continue
        for a, b in pairs:
            xs += [corner[a, 0], corner[b, 0], None]
            ys += [corner[a, 1], corner[b, 1], None]
            zs += [corner[a, 2], corner[b, 2], None]
            hover += [text, text, None]
    return go.Scatter3d(
        x=xs,
        y=ys,
        z=zs,
        mode='lines',
        line=dict(color=colour, width=5, dash=dash),
        name=name,
        legendgroup=group,
        hovertext=hover,
        hoverinfo='text',
    )


def _centre_trace(go, boxes, texts: List[str], colour: str, group: str):
    """Markers at the box centres carrying the hover text (easier to hit than a line)."""
    centres = boxes.gravity_center.cpu().numpy()
    keep = np.isfinite(centres).all(1)
    return go.Scatter3d(
        x=centres[keep, 0],
        y=centres[keep, 1],
        z=centres[keep, 2],
        mode='markers',
        marker=dict(size=4, color=colour, symbol='diamond'),
        legendgroup=group,
        showlegend=False,
        hovertext=[t for t, k in zip(texts, keep) if k],
        hoverinfo='text',
    )


def _box_texts(points, boxes, labels, scores, class_names, heading: str) -> List[str]:
    stats = box_points(points, boxes)
    texts = []
    for i in range(len(boxes)):
        parts = [heading, f'<b>{class_name(labels[i], class_names)}</b>']
        if scores is not None:
            parts[-1] += f' score {float(scores[i]):.2f}'
        parts.append(f'range {stats.ranges[i]:.1f} m, {stats.num_points[i]} points')
        parts.append(f'radial speed {_speed(stats.radial_speeds[i])}')
        texts.append('<br>'.join(parts))
    return texts


def _object_traces(go, points, objects: Dict, referents: List[np.ndarray], class_names):
    """The layer of the frame's objects that are no prompt's referent."""
    boxes = as_boxes(objects.get('bboxes_3d'))
    if boxes is None or not len(boxes):
        return []
    labels = np.asarray(objects.get('labels_3d', np.zeros(len(boxes))), dtype=int)
    if len(labels) != len(boxes):
        raise ValueError(f'objects: {len(labels)} labels_3d for {len(boxes)} bboxes_3d')
    tensor = boxes.tensor[:, :7].cpu().numpy()
    known = np.concatenate(referents) if referents else np.zeros((0, 7))
    keep = [i for i, box in enumerate(tensor) if not np.isclose(known, box, atol=1e-3).all(1).any()]
    if not keep:
        return []
    boxes, labels = boxes[keep], labels[keep]
    heading = 'other object' if referents else 'object of the frame'
    name = f'{"other objects" if referents else "objects of the frame"} ({len(boxes)})'
    texts = _box_texts(points, boxes, labels, None, class_names, heading)
    return [
        _box_trace(go, boxes, texts, OTHER_COLOUR, name, 'objects', 'dot'),
        _centre_trace(go, boxes, texts, OTHER_COLOUR, 'objects'),
    ]


def scene_page(
    points: np.ndarray,
    results: Sequence[Dict],
    class_names: Sequence[str] = ('Pedestrian', 'Cyclist', 'Car'),
    title: str = '',
    colour_dim: Optional[int] = VELOCITY_DIM,
    score_thr: float = 0.0,
    objects: Optional[Dict] = None,
    lidar_points: Optional[np.ndarray] = None,
):
    """The plotly figure of a frame and its prompts' boxes.

    Each prompt has the layer of its boxes and, when its result names them, the layer of its
    referents (``gt_bboxes_3d``: "referents"; "ground truth" for a result without a prompt).
    The frame's objects (``objects``, e.g. a label file's) are one layer of their own: those
    that are no prompt's referent, "other objects" (or "objects of the frame" when no result
    names referents), never listed as a prompt's ground truth.

    Args:
        points: (N, C) sensor-frame points (x forward, y left, z up; m).
        results: One dict per prompt, as :class:`~t2r_plugin.apis.Talk2RadarInferencer`
            returns them: ``prompt``, ``bboxes_3d`` ((K, 7) bottom centre x, y, z, l, w, h,
            yaw), ``scores_3d`` (K,), ``labels_3d`` (K,); optionally ``gt_bboxes_3d`` and
            ``gt_labels_3d`` (the prompt's referents).
        class_names: Names of the class indices.
        title: Page title (default: the number of prompts).
        colour_dim: Point column that colours the points (None: height).
        score_thr: Boxes below this score are left out.
        objects: The frame's objects, ``bboxes_3d`` ((J, 7), as above) and ``labels_3d``
            (J,), or None.
        lidar_points: (L, C) a multi-sensor frame's LiDAR cloud in the frame of ``points``
            (then its radar points): a layer of its own, small markers of one grey
            (:data:`~t2r_plugin.visualization.bev.LIDAR_COLOUR`); None: no such layer.

    Returns:
        ``plotly.graph_objects.Figure``.
    """
    import plotly.graph_objects as go

    points = np.asarray(points, dtype=np.float32)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f'an interactive page needs (N, C >= 3) points, got {points.shape}')
    traces = []
    if lidar_points is not None:
        lidar_points = np.asarray(lidar_points, dtype=np.float32)
        if lidar_points.ndim != 2 or lidar_points.shape[1] < 3:
            raise ValueError(f'lidar_points must be (L, C >= 3), got {lidar_points.shape}')
        traces.append(
            go.Scatter3d(
                x=lidar_points[:, 0],
                y=lidar_points[:, 1],
                z=lidar_points[:, 2],
                mode='markers',
                name=f'LiDAR points ({len(lidar_points)})',
                marker=dict(size=1.2, color=LIDAR_COLOUR),
                hoverinfo='skip',
            )
        )
    if len(points):
        scale = point_colour_scale(points, colour_dim)
        names = _RADAR_NAMES if points.shape[1] == len(_RADAR_NAMES) else None
        ranges = np.hypot(points[:, 0], points[:, 1])
        if names:
            hover = [
                f'range {r:.1f} m<br>v_r_comp {p[5]:+.2f} m/s<br>RCS {p[3]:.1f}<br>time {p[6]:g}'
                for p, r in zip(points, ranges)
            ]
        else:
            hover = [f'range {r:.1f} m<br>z {p[2]:.2f} m' for p, r in zip(points, ranges)]
        traces.append(
            go.Scatter3d(
                x=points[:, 0],
                y=points[:, 1],
                z=points[:, 2],
                mode='markers',
                name=f'{"radar points" if lidar_points is not None else "points"} ({len(points)})',
                marker=dict(
                    size=2.5,
                    color=scale.values,
                    colorscale='RdBu_r',
                    cmin=scale.vmin,
                    cmax=scale.vmax,
                    colorbar=dict(title=dict(text=scale.label), x=1.0, len=0.6),
                ),
                hovertext=hover,
                hoverinfo='text',
            )
        )
    referents: List[np.ndarray] = []
    for k, res in enumerate(results):
        prompt = str(res.get('prompt') or ('(no prompt)' if 'prompt' in res else f'prompt {k}'))
        heading = plotly_text(shorten(prompt, 60))
        colour = LAYER_COLOURS[k % len(LAYER_COLOURS)]
        short = shorten(prompt, 48)
        boxes = as_boxes(res.get('bboxes_3d'))
        if boxes is not None and len(boxes):
            scores = np.asarray(res.get('scores_3d', np.ones(len(boxes))), dtype=float)
            labels = np.asarray(res.get('labels_3d', np.zeros(len(boxes))), dtype=int)
            keep = np.nonzero(scores >= score_thr)[0]
            boxes, scores, labels = boxes[keep], scores[keep], labels[keep]
        else:
            scores = labels = None
        group = f'prompt{k}'
        name = f'{k + 1}: {plotly_text(short)} ({0 if boxes is None else len(boxes)} boxes)'
        if boxes is not None and len(boxes):
            texts = _box_texts(points, boxes, labels, scores, class_names, heading)
            traces.append(_box_trace(go, boxes, texts, colour, name, group, 'solid'))
            traces.append(_centre_trace(go, boxes, texts, colour, group))
        else:  # an empty layer still gets its legend entry: the prompt found nothing
            traces.append(
                go.Scatter3d(x=[None], y=[None], z=[None], mode='lines', name=name,
                             legendgroup=group, line=dict(color=colour))
            )  # fmt: skip
        gt = as_boxes(res.get('gt_bboxes_3d'))
        if gt is not None and len(gt):
            # a prompt's ground truth is what it refers to; without a prompt, every object
            kind = 'referent' if res.get('prompt') else 'ground truth'
            gt_labels = np.asarray(res.get('gt_labels_3d', np.zeros(len(gt))), dtype=int)
            texts = _box_texts(points, gt, gt_labels, None, class_names, f'{heading} ({kind})')
            gt_name = f'{k + 1}: {"referents" if kind == "referent" else kind} ({len(gt)})'
            traces.append(_box_trace(go, gt, texts, GT_COLOUR, gt_name, group + 'gt', 'dash'))
            traces.append(_centre_trace(go, gt, texts, GT_COLOUR, group + 'gt'))
            referents.append(gt.tensor[:, :7].cpu().numpy())
    if objects is not None:
        traces += _object_traces(go, points, objects, referents, class_names)
    traces.append(  # the ego sensor
        go.Scatter3d(x=[0], y=[0], z=[0], mode='markers', name='sensor',
                     marker=dict(size=6, color='black', symbol='diamond'), hovertext=['sensor'],
                     hoverinfo='text')
    )  # fmt: skip
    fig = go.Figure(traces)
    fig.update_layout(
        title=dict(text=plotly_text(title or f'{len(results)} prompt(s)'), font=dict(size=14)),
        scene=dict(
            aspectmode='data',
            xaxis_title='x forward (m)',
            yaxis_title='y left (m)',
            zaxis_title='z up (m)',
            # from above and behind the sensor, looking ahead: the BEV's orientation
            camera=dict(eye=dict(x=-1.0, y=0, z=1.6), center=dict(x=0.0, y=0, z=-0.25)),
        ),
        legend=dict(
            x=0.0,
            y=1.0,
            xanchor='left',
            yanchor='top',
            bgcolor='rgba(255,255,255,0.8)',
            title=dict(text='layers (click to show or hide)'),
        ),
        margin=dict(l=0, r=0, t=40, b=0),
        hovermode='closest',
    )
    return fig


def write_html(out_file: str, points: np.ndarray, results: Sequence[Dict], **kwargs) -> str:
    """Write :func:`scene_page` as one self-contained HTML file (plotly.js inside).

    Written atomically (:func:`t2r_plugin.io.outputs.atomic_write_text`); the folder is created.

    Args:
        out_file: The ``.html`` file.
        points: See :func:`scene_page`.
        results: See :func:`scene_page`.
        **kwargs: ``class_names``, ``title``, ``colour_dim``, ``score_thr``, ``objects``,
            ``lidar_points``.

    Returns:
        ``out_file``.
    """
    fig = scene_page(points, results, **kwargs)
    page = fig.to_html(
        include_plotlyjs=True,
        include_mathjax=False,
        full_html=True,
        default_height='96vh',  # the page is the scene: fill the window
        config=dict(displaylogo=False, responsive=True),
    )
    os.makedirs(os.path.dirname(os.path.abspath(out_file)), exist_ok=True)
    atomic_write_text(out_file, page)
    return out_file
