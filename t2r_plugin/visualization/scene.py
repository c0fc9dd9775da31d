"""One picture of a prompt: the camera view beside the BEV, the prompt as title.

What is drawn is one :class:`~t2r_plugin.visualization.content.Scene`. Frames without a camera
image (or pictures asked without one) fall back to the BEV alone. Both views share the boxes,
their texts (every ground-truth box, the best ``label_top_k`` predictions) and one colour bar
of the points (compensated radial velocity for radar); a multi-sensor scene's LiDAR cloud
(``Scene.lidar_points``) is drawn in both views as small grey dots under the radar points.
"""

from __future__ import annotations

import os
import textwrap
from typing import BinaryIO, Optional, Sequence, Union

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from t2r_plugin.visualization.bev import (
    DEFAULT_RANGE,
    VELOCITY_DIM,
    draw_bev,
    freeze_layout,
    label_bev,
    point_colour_scale,
    rasterize,
)
from t2r_plugin.visualization.boxes import DEFAULT_LABEL_TOP_K, box_layers
from t2r_plugin.visualization.camera import draw_camera, has_camera, label_camera, load_image
from t2r_plugin.visualization.content import Scene, as_scene


def scene_figure(
    scene: Union[Scene, np.ndarray],
    prompt: Optional[str] = None,
    *,
    point_cloud_range: Sequence[float] = DEFAULT_RANGE,
    colour_dim: Optional[int] = VELOCITY_DIM,
    score_thr: float = 0.0,
    label_top_k: int = DEFAULT_LABEL_TOP_K,
    dpi: int = 110,
    **fields,
) -> Figure:
    """The Matplotlib figure of one scene (see :func:`render_scene` for the arguments).

    The figure has an Agg canvas (headless); its axes are ``fig.t2r_axes`` (``'camera'`` when
    drawn, ``'bev'``).
    """
    scene = as_scene(scene, prompt, **fields)
    points, image = scene.points, scene.image
    if isinstance(image, (str, os.PathLike)):
        image = load_image(str(image))
    with_camera = has_camera(image, scene.lidar2cam, scene.cam2img)
    layers = box_layers(scene, score_thr, label_top_k)
    colours = point_colour_scale(points, colour_dim) if len(points) else None
    if with_camera:
        height, width = image.shape[:2]
        cam_width = 5.6 * width / height
        fig = Figure(figsize=(cam_width + 6.6, 6.2), dpi=dpi, layout='constrained')
        grid = fig.add_gridspec(1, 2, width_ratios=[cam_width, 6.2])
        cam_ax, bev_ax = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    else:
        fig = Figure(figsize=(6.6, 6.2), dpi=dpi, layout='constrained')
        cam_ax, bev_ax = None, fig.add_subplot(1, 1, 1)
    FigureCanvasAgg(fig)
    scatter, bev_anchors = draw_bev(
        bev_ax, points, layers, point_cloud_range, colour_dim, scene.lidar_points
    )
    if scatter is not None:
        fig.colorbar(scatter, ax=bev_ax, fraction=0.04, pad=0.02, label=scatter.t2r_label)
    cam_anchors = None
    if cam_ax is not None:
        cam_anchors = draw_camera(
            cam_ax,
            image,
            points,
            layers,
            scene.lidar2cam,
            scene.cam2img,
            colours,
            lidar_points=scene.lidar_points,
        )
        cam_ax.set_title('camera (image_2)', fontsize=8)
        bev_ax.set_title("bird's-eye view", fontsize=8)
    fig.suptitle('\n'.join(textwrap.wrap(scene.prompt, 110)) or '(no prompt)', fontsize=10)
    freeze_layout(fig)
    label_bev(bev_ax, layers, bev_anchors)
    if cam_ax is not None:
        label_camera(cam_ax, layers, cam_anchors)
    fig.t2r_axes = dict(bev=bev_ax, **({'camera': cam_ax} if cam_ax is not None else {}))
    return fig


def render_scene(
    scene: Union[Scene, np.ndarray],
    prompt: Optional[str] = None,
    *,
    point_cloud_range: Sequence[float] = DEFAULT_RANGE,
    colour_dim: Optional[int] = VELOCITY_DIM,
    score_thr: float = 0.0,
    label_top_k: int = DEFAULT_LABEL_TOP_K,
    out_file: Union[None, str, os.PathLike, BinaryIO] = None,
    dpi: int = 110,
    **fields,
) -> np.ndarray:
    """Render the camera view (when the scene has an image) beside the BEV of one scene.

    Args:
        scene: What to draw (:class:`~t2r_plugin.visualization.content.Scene`: points,
            prompt, ground-truth / other / predicted boxes, camera image and calibration), or
            its points with ``prompt`` and the other fields as keywords
            (``render_scene(points, prompt, gt_boxes=..., image=...)``, see :func:`as_scene`).
        prompt: The prompt (the title), with points for ``scene``.
        point_cloud_range: (x0, y0, z0, x1, y1, z1) extent of the BEV, m.
        colour_dim: Point column that sets the colour (None: height).
        score_thr: Predictions below it are not drawn.
        label_top_k: Only the best ``label_top_k`` predictions get a text (every ground-truth
            box has one).
        out_file: Where to write the PNG, if given: a path (written atomically) or an open
            binary file.
        dpi: Resolution.
        **fields: :class:`Scene` fields, with points for ``scene``.

    Returns:
        The picture, (H, W, 3) uint8 RGB.
    """
    fig = scene_figure(
        scene,
        prompt,
        point_cloud_range=point_cloud_range,
        colour_dim=colour_dim,
        score_thr=score_thr,
        label_top_k=label_top_k,
        dpi=dpi,
        **fields,
    )
    return rasterize(fig, out_file)
