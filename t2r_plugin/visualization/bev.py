"""Bird's-eye-view pictures of a prompt, its radar/LiDAR points and ground-truth/predicted boxes.

The picture is drawn as the driver sees it: forward (sensor x) points up and left (sensor y) is
on the left, so "the car on the left" is on the left of the picture.
"""

from __future__ import annotations

import os
import textwrap
from dataclasses import dataclass
from typing import BinaryIO, Optional, Sequence, Union

import numpy as np

# The Agg canvas directly (no pyplot): headless, and no global backend switch for the user.
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from t2r_plugin.io.outputs import atomic_write
from t2r_plugin.visualization.boxes import (
    DEFAULT_LABEL_TOP_K,
    GT_COLOUR,
    PRED_COLOUR,
    BoxLayer,
    box_layers,
    place_labels,
)
from t2r_plugin.visualization.content import Scene, as_scene

__all__ = [
    'render_bev',
    'draw_bev',
    'label_bev',
    'point_colour_scale',
    'freeze_layout',
    'rasterize',
    'write_png',
    'GT_COLOUR',
    'PRED_COLOUR',
    'LIDAR_COLOUR',
]

DEFAULT_RANGE = (0.0, -25.6, -3.0, 51.2, 25.6, 2.0)
#: Column of VoD radar points holding the ego-motion compensated radial velocity (m/s).
VELOCITY_DIM = 5
#: The one colour of a second (LiDAR) cloud: a neutral grey, apart from the radar's scale.
LIDAR_COLOUR = '#8c8c8c'
#: Marker sizes (points^2) of the LiDAR dots and of the radar points drawn over them.
LIDAR_SIZE = 2.0
RADAR_OVER_LIDAR_SIZE = 12.0


@dataclass
class ColourScale:
    """How points are coloured: one value per point, a colour map and its limits."""

    values: np.ndarray
    cmap: str
    vmin: float
    vmax: float
    label: str


def point_colour_scale(points: np.ndarray, colour_dim: Optional[int] = VELOCITY_DIM) -> ColourScale:
    """Colours of (N, C) points.

    Column ``colour_dim`` (m/s) on a diverging scale centred on 0 when the points have it
    (radar: compensated radial velocity), else height z (m).
    """
    if colour_dim is not None and points.shape[1] > colour_dim:
        values = points[:, colour_dim]
        vmax = max(1.0, float(np.nanmax(np.abs(values)))) if len(values) else 1.0
        return ColourScale(values, 'coolwarm', -vmax, vmax, 'v_r compensated (m/s)')
    values = points[:, 2]
    lo, hi = (float(np.nanmin(values)), float(np.nanmax(values))) if len(values) else (0.0, 1.0)
    return ColourScale(values, 'viridis', lo, hi, 'height z (m)')


def _visible(boxes, extent: Sequence[float]) -> np.ndarray:
    """Boxes whose centre lies in ``extent`` (x0, y0, x1, y1) and whose values are finite.

    Far-off or degenerate boxes of an untrained model would otherwise overflow the rasterizer.
    """
    x0, y0, x1, y1 = extent
    centres = boxes.gravity_center[:, :2].cpu().numpy()
    dims = boxes.dims.cpu().numpy()
    yaws = boxes.yaw.cpu().numpy()
    return (
        np.isfinite(centres).all(1)
        & np.isfinite(dims).all(1)
        & np.isfinite(yaws)
        & (centres[:, 0] >= x0)
        & (centres[:, 0] <= x1)
        & (centres[:, 1] >= y0)
        & (centres[:, 1] <= y1)
    )


def _draw_layer(ax, layer: BoxLayer, extent: Sequence[float]) -> np.ndarray:
    """Footprints and headings of a layer's boxes; returns the label anchors (NaN: none)."""
    boxes = layer.boxes
    inside = _visible(boxes, extent)
    # the four bottom corners in drawing order (mmdet3d's corner numbering)
    feet = boxes.corners[:, [0, 3, 7, 4], :2].cpu().numpy()
    centres = boxes.gravity_center[:, :2].cpu().numpy()
    yaws = boxes.yaw.cpu().numpy()
    lengths = boxes.dims[:, 0].cpu().numpy()
    anchors = np.full((len(boxes), 2), np.nan)
    for i in np.nonzero(inside)[0]:
        closed = np.vstack([feet[i], feet[i][:1]])
        style = dict(color=layer.colour, lw=1.6, clip_on=True)
        ax.plot(-closed[:, 1], closed[:, 0], ls=layer.linestyle, **style)
        # heading: from the centre to the middle of the front face
        front = centres[i] + 0.5 * lengths[i] * np.array([np.cos(yaws[i]), np.sin(yaws[i])])
        ax.plot([-centres[i, 1], -front[1]], [centres[i, 0], front[0]], **style)
        # ground truth labelled below its footprint, predictions above
        below = layer.linestyle != '--'
        edge = closed[:, 0].min() if below else closed[:, 0].max()
        anchors[i] = (-centres[i, 1], edge)
    return anchors


def draw_bev(
    ax,
    points: np.ndarray,
    layers: Sequence[BoxLayer],
    point_cloud_range: Sequence[float] = DEFAULT_RANGE,
    colour_dim: Optional[int] = VELOCITY_DIM,
    lidar_points: Optional[np.ndarray] = None,
):
    """Draw the BEV of points and box layers into ``ax`` (texts: :func:`label_bev`).

    Args:
        ax: Matplotlib axes.
        points: (N, C) points in the sensor frame (x forward, y left, z up; m).
        layers: Box layers (:func:`~t2r_plugin.visualization.boxes.box_layers`).
        point_cloud_range: (x0, y0, z0, x1, y1, z1) extent of the picture, m.
        colour_dim: Point column that sets the colour (see :func:`point_colour_scale`).
        lidar_points: (L, C) a second, LiDAR cloud in the same frame, or None: small dots of
            :data:`LIDAR_COLOUR` under ``points``, which are then drawn larger with a black
            edge; the legend names both clouds.

    Returns:
        ``(scatter, anchors)``: the points' scatter artist (None without points) and per
        layer the (N, 2) label anchors for :func:`label_bev`.
    """
    x0, y0, _, x1, y1, _ = point_cloud_range
    ax.set_facecolor('#f7f7f7')
    # range rings every 10 m from the sensor
    angles = np.linspace(0, 2 * np.pi, 361)
    for r in range(10, int(np.hypot(max(abs(x0), abs(x1)), max(abs(y0), abs(y1)))) + 1, 10):
        ax.plot(-r * np.sin(angles), r * np.cos(angles), color='#bbbbbb', lw=0.6, zorder=0)
        if x0 <= r <= x1:
            ax.text(0.3, r, f'{r} m', color='#888888', fontsize=7, va='bottom', clip_on=True)
    scatter = None
    two_clouds = lidar_points is not None
    if two_clouds and len(lidar_points):
        ax.scatter(
            -lidar_points[:, 1],
            lidar_points[:, 0],
            c=LIDAR_COLOUR,
            s=LIDAR_SIZE,
            linewidths=0,
            zorder=0.9,
        )
    if len(points):
        scale = point_colour_scale(points, colour_dim)
        style = dict(s=6, linewidths=0)
        if two_clouds:  # the radar's stationary points are near-grey: an edge sets them apart
            style = dict(s=RADAR_OVER_LIDAR_SIZE, linewidths=0.4, edgecolors='black')
        scatter = ax.scatter(
            -points[:, 1],
            points[:, 0],
            c=scale.values,
            cmap=scale.cmap,
            vmin=scale.vmin,
            vmax=scale.vmax,
            zorder=1,
            **style,
        )
        scatter.t2r_label = ('radar ' if two_clouds else '') + scale.label
    if two_clouds:
        ax.scatter(
            [],
            [],
            s=RADAR_OVER_LIDAR_SIZE,
            c='white',
            edgecolors='black',
            linewidths=0.4,
            label=f'radar points ({len(points)}, colour bar)',
        )
        ax.scatter(
            [], [], s=12, c=LIDAR_COLOUR, linewidths=0, label=f'LiDAR points ({len(lidar_points)})'
        )
    anchors = [_draw_layer(ax, layer, (x0, y0, x1, y1)) for layer in layers]
    # the legend lists what is drawn: the layers the scene holds, with their counts
    for layer in layers:
        ax.plot([], [], color=layer.colour, ls=layer.linestyle, label=layer.legend)
    hidden = sum(layer.hidden_texts for layer in layers)
    if hidden:
        ax.plot([], [], ls='none', label=f'{hidden} more boxes unlabelled')
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc='lower left', fontsize=7)
    ax.plot([0], [0], marker='^', color='black', ms=7)  # the ego sensor
    ax.set_xlim(-y1, -y0)
    ax.set_ylim(x0, x1)
    ax.set_aspect('equal')
    ax.set_xlabel('left  ←  y (m)  →  right')
    ax.set_ylabel('x forward (m)')
    ax.set_xticks(ax.get_xticks())
    ax.set_xticklabels([f'{-t + 0.0:g}' for t in ax.get_xticks()])
    ax.set_xlim(-y1, -y0)
    return scatter, anchors


def label_bev(ax, layers: Sequence[BoxLayer], anchors: Sequence[np.ndarray]) -> None:
    """Write the layers' texts at their anchors, none overlapping (after the layout is final)."""
    ax.apply_aspect()
    for layer, where in zip(layers, anchors):
        place_labels(ax, where, layer.texts, layer.colour, below=layer.linestyle != '--')


def freeze_layout(fig: Figure) -> None:
    """Run the figure's layout engine once and keep its result.

    Texts placed afterwards (:func:`~t2r_plugin.visualization.boxes.place_labels`) then see the
    final axes positions.
    """
    fig.draw_without_rendering()
    fig.set_layout_engine('none')


def rasterize(fig: Figure, out_file: Union[None, str, os.PathLike, BinaryIO] = None) -> np.ndarray:
    """Draw ``fig`` on its Agg canvas: the (H, W, 3) uint8 RGB picture.

    Also written as a PNG to ``out_file`` when given (see :func:`write_png`).
    """
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    if out_file:
        write_png(image, out_file)
    return image


def write_png(picture: np.ndarray, out_file: Union[str, os.PathLike, BinaryIO]) -> None:
    """Write an (H, W, 3) uint8 RGB picture as a PNG.

    A path is written atomically (:func:`t2r_plugin.io.outputs.atomic_write`; its folder is
    created), so a failed run leaves an earlier picture as it was; an open binary file gets the
    PNG bytes.
    """
    from PIL import Image

    def save(f: BinaryIO) -> None:
        Image.fromarray(picture).save(f, format='PNG', optimize=True)

    if hasattr(out_file, 'write'):
        save(out_file)
        return
    os.makedirs(os.path.dirname(os.path.abspath(out_file)), exist_ok=True)
    atomic_write(out_file, save)


def render_bev(
    scene: Union[Scene, np.ndarray],
    prompt: Optional[str] = None,
    *,
    point_cloud_range: Sequence[float] = DEFAULT_RANGE,
    colour_dim: Optional[int] = VELOCITY_DIM,
    score_thr: float = 0.0,
    out_file: Union[None, str, os.PathLike, BinaryIO] = None,
    dpi: int = 110,
    label_top_k: int = DEFAULT_LABEL_TOP_K,
    **fields,
) -> np.ndarray:
    """Render the BEV picture of a scene (its camera image, if any, is not drawn).

    Args:
        scene: What to draw (:class:`~t2r_plugin.visualization.content.Scene`), or its points
            with ``prompt`` and the other fields as keywords (:func:`as_scene`). Radar points
            (C = 7) are coloured by column ``colour_dim`` (5 = compensated radial velocity,
            m/s); with ``colour_dim=None`` or fewer columns, by height z.
        prompt: The prompt (the title), with points for ``scene``.
        point_cloud_range: (x0, y0, z0, x1, y1, z1) extent of the picture, m.
        colour_dim: Point column that sets the colour.
        score_thr: Predictions below this score are not drawn.
        out_file: If given, the PNG is written there (a path, or an open binary file).
        dpi: Resolution of the written picture.
        label_top_k: Only the best ``label_top_k`` predictions (by score) get a text.
        **fields: :class:`Scene` fields, with points for ``scene``.

    Returns:
        np.ndarray: the picture, (H, W, 3) uint8 RGB.
    """
    scene = as_scene(scene, prompt, **fields)
    layers = box_layers(scene, score_thr, label_top_k)
    fig = Figure(figsize=(6.4, 5.6), dpi=dpi, layout='constrained')
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    scatter, anchors = draw_bev(
        ax, scene.points, layers, point_cloud_range, colour_dim, scene.lidar_points
    )
    if scatter is not None:
        fig.colorbar(scatter, ax=ax, fraction=0.04, pad=0.02, label=scatter.t2r_label)
    ax.set_title('\n'.join(textwrap.wrap(scene.prompt, 70)) or '(no prompt)', fontsize=9)
    freeze_layout(fig)
    label_bev(ax, layers, anchors)
    return rasterize(fig, out_file)
