"""``Talk2RadarVisualizer``: mmdet3d's visualizer drawing the prompt pictures (camera + BEV).

With ``visualizer = dict(type='Talk2RadarVisualizer', ...)`` (the shipped dataset base) and
mmdet3d's own ``Det3DVisualizationHook`` (``default_hooks.visualization``,
``vis_task='lidar_det'``, ``draw=True``), validation and testing draw one picture per prompt:
the camera view beside the BEV when the sample's metainfo holds an ``img_path`` (the infos
have an ``image_2`` file) and ``lidar2cam`` / ``cam2img``, else the BEV alone. No open3d is
needed. An ``img_path`` that names no file gives the BEV alone (logged once).

Where the pictures go:

- ``mim test mmdet3d CONFIG --checkpoint CKPT --show-dir DIR --task lidar_det``: one PNG per
  prompt, ``<work_dir>/<timestamp>/DIR/<prompt_id>.png`` (mmdet3d names the file after the
  point file, so the prompts of one frame would overwrite each other; the prompt id is used
  instead; a VoD sample without a prompt keeps ``<frame_id>.png``). The hook draws no ground
  truth unless ``--cfg-options default_hooks.visualization.draw_gt=True``, and predictions
  from ``--score-thr`` (default 0.1); the legend lists only what is drawn;
- validation during training: the visualizer's backends (``LocalVisBackend``:
  ``<work_dir>/<timestamp>/vis_data/vis_image/<prompt_id>_<step>.png``);
- ``--show``: a window per picture where a display is available; without one, a single log
  line says to use ``--show-dir`` and nothing else happens (no crash, no open3d).

A multi-sensor sample whose metainfo holds its ``sensors`` entry (the multi-sensor configs'
``meta_keys``) is drawn with every cloud in the reference frame: radar by velocity, LiDAR
grey (:func:`sample_clouds`).
"""

from __future__ import annotations

import os
import os.path as osp
import sys
from typing import Optional, Sequence

import numpy as np
from mmdet3d.registry import VISUALIZERS
from mmdet3d.structures import Det3DDataSample
from mmdet3d.visualization import Det3DLocalVisualizer
from mmengine.logging import print_log
from mmengine.visualization import Visualizer

from t2r_plugin.io.file_names import id_file_path
from t2r_plugin.visualization.bev import DEFAULT_RANGE, VELOCITY_DIM, write_png
from t2r_plugin.visualization.boxes import DEFAULT_LABEL_TOP_K
from t2r_plugin.visualization.content import DEFAULT_CLASSES, Scene
from t2r_plugin.visualization.scene import render_scene

#: Matplotlib backends that draw to files only.
_FILE_BACKENDS = ('agg', 'cairo', 'pdf', 'pgf', 'ps', 'svg', 'template')


def why_no_window() -> Optional[str]:
    """Why pictures cannot be shown in a window here (None when they can)."""
    if sys.platform.startswith('linux') and not (
        os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')
    ):
        return 'no display (DISPLAY is not set)'
    import matplotlib

    backend = str(matplotlib.get_backend()).lower()
    if backend in _FILE_BACKENDS:
        return f'matplotlib backend {backend!r} cannot open windows'
    return None


def sample_clouds(sensors: dict, fallback: np.ndarray) -> tuple:
    """``(points, lidar_points)`` of a multi-sensor sample for its picture.

    Every sensor's file of the sample's ``sensors`` entry (``lidar_path``, ``num_pts_feats``,
    ``lidar2ref``; the multi-sensor configs pack it as a meta key) is read and moved into the
    reference frame as :class:`~t2r_plugin.datasets.transforms.multi_sensor.LoadMultiSensorPoints`
    moves it; the 7-column (radar) clouds are ``points``, the 4-column (LiDAR) ones
    ``lidar_points``. ``fallback`` (the hook's points) is kept when there is no radar cloud.
    """
    from mmengine.fileio import get

    from t2r_plugin.datasets.transforms.multi_sensor import to_reference_frame

    radar, lidar = [], []
    for entry in sensors.values():
        width = int(entry['num_pts_feats'])
        cloud = np.frombuffer(get(entry['lidar_path']), dtype=np.float32).reshape(-1, width)
        cloud = to_reference_frame(cloud, entry['lidar2ref'])
        (radar if width == 7 else lidar if width == 4 else []).append(cloud)
    points = np.concatenate(radar) if radar else fallback
    if not radar and fallback is not None and fallback.shape[1] == 4:
        points = np.zeros((0, 7), np.float32)  # the hook's cloud is the LiDAR drawn below
    return points, (np.concatenate(lidar) if lidar else None)


@VISUALIZERS.register_module()
class Talk2RadarVisualizer(Det3DLocalVisualizer):
    """Draws :func:`~t2r_plugin.visualization.render_scene` pictures of data samples.

    Args:
        name: The visualizer instance's name (mmengine's ManagerMixin).
        point_cloud_range: (x0, y0, z0, x1, y1, z1) extent of the BEV, m.
        colour_dim: Point column that colours the points (5 = compensated radial velocity of
            VoD radar; ``None`` colours by height).
        use_camera: Draw the camera view when a sample has an image (else the BEV alone).
        label_top_k: Texts for the best ``label_top_k`` predictions only.
        **kwargs: Passed to :class:`Det3DLocalVisualizer` (``vis_backends``, ``save_dir`` ...).
    """

    def __init__(
        self,
        name: str = 'visualizer',
        point_cloud_range: Sequence[float] = DEFAULT_RANGE,
        colour_dim: Optional[int] = VELOCITY_DIM,
        use_camera: bool = True,
        label_top_k: int = DEFAULT_LABEL_TOP_K,
        **kwargs,
    ) -> None:
        super().__init__(name=name, **kwargs)
        self.point_cloud_range = tuple(point_cloud_range)
        self.colour_dim = colour_dim
        self.use_camera = use_camera
        self.label_top_k = label_top_k
        self._told = set()  # the kinds of warning already logged

    def render(
        self,
        points: np.ndarray,
        data_sample: Det3DDataSample,
        draw_gt: bool = True,
        draw_pred: bool = True,
        pred_score_thr: float = 0.0,
    ) -> np.ndarray:
        """The (H, W, 3) uint8 picture of one sample; see :func:`render_scene`.

        Only what is drawn is in the legend: mmdet3d's ``Det3DVisualizationHook`` passes
        ``draw_gt=False`` unless its config sets ``draw_gt=True``.
        """
        classes = (self.dataset_meta or {}).get('classes', DEFAULT_CLASSES)
        meta = data_sample.metainfo
        image = meta.get('img_path') if self.use_camera else None
        if isinstance(image, (list, tuple)):  # multi-view samples: the first camera
            image = image[0] if image else None
        if image and not osp.isfile(image):
            # a picture is not worth stopping a test run for: the BEV alone, said once
            self._warn_once(
                'image', f'{image}: image file not found; the pictures show the BEV alone'
            )
            image = None
        lidar_points = None
        if isinstance(meta.get('sensors'), dict):  # a multi-sensor sample: every cloud
            points, lidar_points = sample_clouds(meta['sensors'], points)
        scene = Scene.from_data_sample(
            points,
            data_sample,
            classes,
            draw_gt,
            draw_pred,
            image=image or None,
            lidar_points=lidar_points,
        )
        return render_scene(
            scene,
            point_cloud_range=self.point_cloud_range,
            colour_dim=self.colour_dim,
            score_thr=pred_score_thr,
            label_top_k=self.label_top_k,
        )

    def add_datasample(
        self,
        name: str,
        data_input: dict,
        data_sample: Optional[Det3DDataSample] = None,
        draw_gt: bool = True,
        draw_pred: bool = True,
        show: bool = False,
        wait_time: float = 0,
        out_file: Optional[str] = None,
        o3d_save_path: Optional[str] = None,
        vis_task: str = 'lidar_det',
        pred_score_thr: float = 0.3,
        step: int = 0,
        **kwargs,
    ) -> None:
        """Draw the picture of ``data_sample`` and store it (a file and/or the backends).

        Matches ``Det3DLocalVisualizer.add_datasample`` so mmdet3d's hooks and tools call it
        unchanged. A file path (``out_file`` / ``o3d_save_path``, as ``--show-dir`` makes
        them) keeps its folder and is named ``<prompt_id>.png`` when the sample has a prompt
        id. ``show`` opens a window where possible, else says once what to use instead.
        """
        points = data_input.get('points')
        if points is None:
            raise ValueError(
                'Talk2RadarVisualizer needs data_input["points"] '
                '(use vis_task="lidar_det" in Det3DVisualizationHook)'
            )
        if hasattr(points, 'tensor'):
            points = points.tensor
        points = np.asarray(points.cpu() if hasattr(points, 'cpu') else points)
        data_sample = data_sample if data_sample is not None else Det3DDataSample()
        image = self.render(points, data_sample, draw_gt, draw_pred, pred_score_thr)
        prompt_id = data_sample.metainfo.get('prompt_id')
        path = out_file or o3d_save_path
        if path:
            if prompt_id:  # an id from data names the file: it must stay in the folder
                path = id_file_path(osp.dirname(path), prompt_id, '.png', 'prompt_id')
            write_png(image, path)
        elif not show:
            self.add_image(str(prompt_id) if prompt_id else name, image, step)
        if show:
            self._show(image, str(prompt_id or name), wait_time)

    def _show(self, image: np.ndarray, win_name: str, wait_time: float) -> None:
        reason = why_no_window()
        if reason is None:
            # mmengine's Matplotlib window (Det3DLocalVisualizer.show is open3d's)
            Visualizer.show(self, image, win_name=win_name, wait_time=wait_time)
        else:
            self._warn_once(
                'show',
                f'cannot show pictures ({reason}); use --show-dir DIR to write one PNG per '
                f'prompt instead',
            )

    def _warn_once(self, kind: str, message: str) -> None:
        """Log ``message`` (one line, warning level) the first time a ``kind`` comes up."""
        if kind not in self._told:
            self._told.add(kind)
            print_log(f'{type(self).__name__}: {message}', logger='current', level=30)
