"""View-of-Delft evaluation, vectorised: 3D / BEV AP (11 and 40 recall points) and AOS.

It reproduces the official devkit (``vod.evaluation.Evaluation``, a fork of the KITTI python
evaluation) figure for figure, including its conventions:

* classes Car, Pedestrian, Cyclist; IoU thresholds 0.5 / 0.25 / 0.25 for BEV and 3D; AOS is
  scored on image-box matches at IoU 0.7 / 0.5 / 0.5;
* ground truth with an image box height <= 40 px or occlusion > 4 is ignored, Van is a
  neighbour of Car and Person_sitting of Pedestrian (matches to them are neither TP nor FP);
  detections (of any class) with an image box height < 40 px are ignored;
* the driving corridor keeps camera ``-4 <= x <= 4`` and ``z <= 25`` m for ground truth and
  detections alike; ``DontCare`` image regions absorb unmatched detections (AOS only);
* BEV and 3D IoUs are rounded to float32, like the devkit's float32 kernels.

Two versions of the devkit differ (``devkit=``, :data:`DEVKITS`): ``'repository'`` (the
default) is the devkit's repository (github.com/tudelft-iv/view-of-delft-dataset since commit
ae5a21e, Dec 2022, "remove debugging changes to the eval script. fixes issue #26");
``'pypi-1.0.3'`` is the PyPI package ``vod-tudelft`` 1.0.3, which still has those debugging
offsets: detections' yaw is increased by 0.01 rad in the BEV / 3D overlaps and their image
boxes by 0.01 px in the image overlaps.

Instead of the devkit's per-threshold, per-frame loops it runs the greedy assignment for all
frames at once, on the few (detection, ground truth) pairs that pass the IoU threshold, and once
per distinct set of detections a score threshold leaves in a frame.

Plain arrays in, figures out: the inputs are per-frame annotation dicts
(:mod:`t2r_plugin.evaluation.functional.annotations`), the output a flat dict of floats.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple, Union

import numpy as np

from t2r_plugin.errors import EvaluationWarning, InvalidInputError
from t2r_plugin.evaluation.functional.annotations import (
    Annotation,
    empty_annotation,
    read_annotation,
)
from t2r_plugin.io.vod_release import KNOWN_CLASS_NAMES
from t2r_plugin.progress import track

#: Benchmark classes, in the devkit's order.
EVAL_CLASSES = ('Car', 'Pedestrian', 'Cyclist')
#: Ground-truth class that is neither counted nor penalised when matched, per class.
NEIGHBOUR_CLASS = {'Car': 'van', 'Pedestrian': 'person_sitting'}
#: Minimum overlap per metric and class (the devkit's second, "0.5" threshold set).
MIN_OVERLAP = {
    '2d': {'Car': 0.7, 'Pedestrian': 0.5, 'Cyclist': 0.5},  # image boxes
    'aos': {'Car': 0.7, 'Pedestrian': 0.5, 'Cyclist': 0.5},  # image boxes
    'bev': {'Car': 0.5, 'Pedestrian': 0.25, 'Cyclist': 0.25},
    '3d': {'Car': 0.5, 'Pedestrian': 0.25, 'Cyclist': 0.25},
}
#: The metrics computed by default (the Talk2Radar figures).
METRICS = ('3d', 'bev', 'aos')
#: Every metric: ``2d`` is the image-box AP (the devkit's ``bbox``), scored on the same
#: image-box matches as AOS.
ALL_METRICS = ('3d', 'bev', '2d', 'aos')
#: Name of each metric's class mean in the result keys.
MEAN_NAMES = {'3d': 'mAP_3d', 'bev': 'mAP_bev', '2d': 'mAP_2d', 'aos': 'mAOS'}
MIN_HEIGHT = 40.0  # px
MAX_OCCLUSION = 4
NUM_SAMPLE_POINTS = 41
_NO_DETECTION = -10000000.0  # the devkit's initial best score
#: The devkit versions whose figures can be reproduced (see the module docstring).
DEVKITS = ('repository', 'pypi-1.0.3')
#: The default: the devkit's repository, without the debugging offsets of PyPI 1.0.3.
DEFAULT_DEVKIT = 'repository'
#: Offsets the PyPI ``vod-tudelft`` 1.0.3 adds to detections: (yaw in rad, image box in px).
_DEVKIT_OFFSETS = {'repository': (0.0, 0.0), 'pypi-1.0.3': (0.01, 0.01)}
#: Class names of VoD and KITTI label files (lower case); others are reported as unknown.
_KNOWN_NAMES = frozenset(n.lower() for n in KNOWN_CLASS_NAMES)


@dataclass(frozen=True)
class EvalArea:
    """A region of the camera frame; boxes whose bottom centre lies outside are ignored.

    Attributes:
        key: Short name used in result keys (``EAA``, ``DCA``, ``depth_0-10m``, ...).
        title: Human readable name.
        x_min, x_max: Lateral limits (m), inclusive.
        z_min: Nearest depth (m), inclusive.
        z_max: Farthest depth (m); inclusive when ``z_max_inclusive`` else exclusive.
        restricted: False for the entire annotated area (no region test at all).
        within: Further areas a box must also lie in (to combine a depth bin with the DCA).
    """

    key: str
    title: str
    x_min: float = -np.inf
    x_max: float = np.inf
    z_min: float = -np.inf
    z_max: float = np.inf
    z_max_inclusive: bool = True
    restricted: bool = True
    within: Tuple['EvalArea', ...] = ()

    def outside(self, location: np.ndarray) -> np.ndarray:
        """(N,) mask of locations (N, 3) outside the area."""
        out = np.zeros(len(location), dtype=bool)
        if self.restricted:
            x, z = location[:, 0], location[:, 2]
            far = z > self.z_max if self.z_max_inclusive else z >= self.z_max
            out = (x < self.x_min) | (x > self.x_max) | (z < self.z_min) | far
        for area in self.within:
            out = out | area.outside(location)
        return out


ENTIRE_AREA = EvalArea('EAA', 'Entire annotated area', restricted=False)
DRIVING_CORRIDOR = EvalArea('DCA', 'Driving corridor area', x_min=-4.0, x_max=4.0, z_max=25.0)
#: The paper's depth bins (camera z, m); the last one is open.
DEPTH_BINS: Tuple[Tuple[float, Optional[float]], ...] = (
    (0, 10),
    (10, 20),
    (20, 30),
    (30, 40),
    (40, 50),
    (50, None),
)


def check_devkit(devkit: str) -> str:
    """Return ``devkit`` if it names one of :data:`DEVKITS`, else raise a one-line error."""
    if devkit not in DEVKITS:
        raise ValueError(f'devkit must be one of {DEVKITS}, got {devkit!r}')
    return devkit


def depth_bin_area(z_min: float, z_max: Optional[float]) -> EvalArea:
    """The area ``z_min <= z < z_max`` (camera depth, m); ``z_max=None`` for an open bin."""
    if z_max is None:
        return EvalArea(f'depth_{z_min:g}+m', f'Depth {z_min:g}+ m', z_min=z_min)
    return EvalArea(
        f'depth_{z_min:g}-{z_max:g}m',
        f'Depth {z_min:g}-{z_max:g} m',
        z_min=z_min,
        z_max=z_max,
        z_max_inclusive=False,
    )


# --------------------------------------------------------------------------- overlaps
def _image_overlap(dt_boxes: np.ndarray, gt_boxes: np.ndarray, union: bool) -> np.ndarray:
    """Pairwise (aligned rows) image-box overlap with the devkit's float operations.

    Args:
        dt_boxes: (P, 4) detection boxes x1, y1, x2, y2 (px).
        gt_boxes: (P, 4) ground-truth boxes, aligned with ``dt_boxes``.
        union: IoU when True, else intersection over the ``dt_boxes`` area.
    """
    b, q = dt_boxes, gt_boxes
    iw = np.minimum(b[:, 2], q[:, 2]) - np.maximum(b[:, 0], q[:, 0])
    ih = np.minimum(b[:, 3], q[:, 3]) - np.maximum(b[:, 1], q[:, 1])
    inter = iw * ih
    b_area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    if union:
        denom = b_area + (q[:, 2] - q[:, 0]) * (q[:, 3] - q[:, 1]) - inter
    else:
        denom = b_area
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where((iw > 0) & (ih > 0), inter / denom, 0.0)


def _bev_corners(bev: np.ndarray) -> np.ndarray:
    """(P, 4, 2) counter-clockwise corners of BEV rectangles (P, 5): x, z, l, w, ry.

    The devkit turns the local corners by -ry in the (x, z) plane: ``x' = cos * u + sin * v``,
    ``z' = -sin * u + cos * v`` for local (u, v) = (+-l/2, +-w/2).
    """
    half_l, half_w = 0.5 * bev[:, 2:3], 0.5 * bev[:, 3:4]
    u = np.concatenate([-half_l, half_l, half_l, -half_l], axis=1)  # (P, 4)
    v = np.concatenate([-half_w, -half_w, half_w, half_w], axis=1)
    cos, sin = np.cos(bev[:, 4:5]), np.sin(bev[:, 4:5])
    return np.stack([cos * u + sin * v + bev[:, 0:1], -sin * u + cos * v + bev[:, 1:2]], axis=2)


def _take_vertices(poly: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``poly[p, index[p, k]]`` for (P, M, 2) vertices and (P, K) indices."""
    return np.take_along_axis(poly, index[..., None].repeat(2, axis=2), axis=1)


def _next_vertex(count: np.ndarray, width: int) -> np.ndarray:
    """(P, width) index of the vertex after each vertex of polygons with ``count`` vertices."""
    idx = np.arange(width)[None, :]
    return np.where(idx + 1 < count[:, None], idx + 1, 0)


def _bev_intersection(dt_bev: np.ndarray, gt_bev: np.ndarray) -> np.ndarray:
    """Intersection areas (m^2) of aligned rotated BEV rectangles (P, 5): x, z, l, w, ry.

    Numpy only (``t2r eval`` needs no torch): each detection rectangle is clipped by the four
    edges of its ground-truth rectangle (Sutherland-Hodgman, all pairs at once) and the area of
    what is left is the shoelace sum. Corners follow the devkit's rotation convention.
    """
    if len(dt_bev) == 0:
        return np.zeros(0)
    clip = _bev_corners(np.asarray(gt_bev, dtype=np.float64))
    poly = _bev_corners(np.asarray(dt_bev, dtype=np.float64))
    count = np.full(len(poly), 4)
    for k in range(4):
        a = clip[:, k, None, :]  # (P, 1, 2)
        edge = clip[:, (k + 1) % 4, None, :] - a
        width = poly.shape[1]
        valid = np.arange(width)[None, :] < count[:, None]
        nxt = _take_vertices(poly, _next_vertex(count, width))
        # > 0: left of the edge, i.e. inside the counter-clockwise clip rectangle
        side = edge[..., 0] * (poly[..., 1] - a[..., 1]) - edge[..., 1] * (poly[..., 0] - a[..., 0])
        side_nxt = edge[..., 0] * (nxt[..., 1] - a[..., 1]) - edge[..., 1] * (
            nxt[..., 0] - a[..., 0]
        )
        inside, inside_nxt = side >= 0, side_nxt >= 0
        crosses = valid & (inside != inside_nxt)
        with np.errstate(divide='ignore', invalid='ignore'):
            t = np.where(crosses, side / (side - side_nxt), 0.0)
        cut = poly + t[..., None] * (nxt - poly)
        # each vertex gives itself (if inside) and the edge's crossing point (if any), in order
        out = np.stack([poly, cut], axis=2).reshape(len(poly), 2 * width, 2)
        keep = np.stack([valid & inside, crosses], axis=2).reshape(len(poly), 2 * width)
        count = keep.sum(axis=1)
        order = np.argsort(~keep, axis=1, kind='stable')[:, : max(int(count.max()), 1)]
        poly = _take_vertices(out, order)
    nxt = _take_vertices(poly, _next_vertex(count, poly.shape[1]))
    cross = poly[..., 0] * nxt[..., 1] - poly[..., 1] * nxt[..., 0]
    valid = np.arange(poly.shape[1])[None, :] < count[:, None]
    area = 0.5 * np.where(valid, cross, 0.0).sum(axis=1)
    return np.where(count >= 3, np.maximum(area, 0.0), 0.0)


class _Boxes:
    """All frames' boxes of one kind (ground truth or detections), concatenated."""

    def __init__(self, annos: Sequence[Annotation], what: str):
        counts = np.array([len(a['name']) for a in annos], dtype=np.int64)
        self.counts = counts
        self.start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.frame = np.repeat(np.arange(len(annos)), counts)
        for i, a in enumerate(annos):
            n = counts[i]
            for key, shape in (('bbox', (n, 4)), ('dimensions', (n, 3)), ('location', (n, 3))):
                if np.shape(a[key]) != shape:
                    raise ValueError(
                        f'{what} frame {i}: {key} has shape {np.shape(a[key])}, expected {shape}'
                    )

        def cat(key: str, shape: Tuple[int, ...]) -> np.ndarray:
            if not annos:
                return np.zeros((0,) + shape[1:])
            return np.concatenate(
                [np.asarray(a[key], dtype=np.float64).reshape(shape) for a in annos]
            )

        self.name = (
            np.concatenate([np.asarray(a['name'], dtype=str).reshape(-1) for a in annos])
            if annos
            else np.zeros(0, str)
        )
        self.lower = np.char.lower(self.name.astype(str))
        self.occluded = cat('occluded', (-1,))
        self.alpha = cat('alpha', (-1,))
        self.bbox = cat('bbox', (-1, 4))
        self.dims = cat('dimensions', (-1, 3))
        self.loc = cat('location', (-1, 3))
        self.ry = cat('rotation_y', (-1,))
        self.score = cat('score', (-1,))
        for key in ('occluded', 'alpha', 'ry', 'score'):
            if len(getattr(self, key)) != len(self.name):
                raise ValueError(f'{what}: {key} length does not match the number of names')
        for key in ('occluded', 'alpha', 'bbox', 'dims', 'loc', 'ry', 'score'):
            values = getattr(self, key)
            bad = (
                ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
                if len(values)
                else np.zeros(0, dtype=bool)
            )
            if bad.any():
                raise ValueError(
                    f'{what} frame {int(self.frame[np.argmax(bad)])}: {key} has NaN/inf values'
                )


class VoDEvaluator:
    """Evaluates detections against ground truth the way the official VoD devkit does.

    Overlaps of all (detection, ground truth) pairs within each frame are computed once; then
    :meth:`evaluate` gives the figures for any areas and any subset of frames.

    Args:
        gt_annos: Per-frame ground-truth annotations (``score`` unused).
        dt_annos: Per-frame detections, aligned with ``gt_annos`` (an empty annotation for a
            frame without detections).
        devkit: Which devkit's figures to reproduce, one of :data:`DEVKITS`: ``'repository'``
            (default) or ``'pypi-1.0.3'`` (with its +0.01 yaw and image-box offsets).
    """

    def __init__(
        self,
        gt_annos: Sequence[Annotation],
        dt_annos: Sequence[Annotation],
        devkit: str = DEFAULT_DEVKIT,
    ):
        self.devkit = check_devkit(devkit)
        self._yaw_offset, self._box_offset = _DEVKIT_OFFSETS[devkit]
        if len(gt_annos) != len(dt_annos):
            raise ValueError(
                f'{len(gt_annos)} ground-truth frames but {len(dt_annos)} detection frames'
            )
        self.num_frames = len(gt_annos)
        self.gt = _Boxes(gt_annos, 'ground truth')
        self.dt = _Boxes(dt_annos, 'detections')
        self._pairs()
        self._overlap_cache: Dict[str, np.ndarray] = {}

    # ---------------------------------------------------------------- pairs and overlaps
    def _pairs(self) -> None:
        """All (detection, ground truth) index pairs of the same frame.

        Only ground truth of an evaluated or neighbour class (the others never take part in a
        match).
        """
        gt, dt = self.gt, self.dt
        relevant = {c.lower() for c in EVAL_CLASSES} | set(NEIGHBOUR_CLASS.values())
        rel_gt = np.flatnonzero(np.isin(gt.lower, list(relevant)))
        ng = np.bincount(gt.frame[rel_gt], minlength=self.num_frames)
        g_start = np.concatenate([[0], np.cumsum(ng)[:-1]]).astype(np.int64)
        per_frame = dt.counts * ng
        total = int(per_frame.sum())
        frame = np.repeat(np.arange(self.num_frames), per_frame)
        offset = np.arange(total) - np.repeat(np.cumsum(per_frame) - per_frame, per_frame)
        ngf = ng[frame]
        self.pair_dt = dt.start[frame] + offset // np.maximum(ngf, 1)
        self.pair_gt = rel_gt[g_start[frame] + offset % np.maximum(ngf, 1)]

    def overlaps(self, metric: str) -> np.ndarray:
        """Overlap of every pair for ``metric`` (``aos``: image IoU, ``bev``, ``3d``)."""
        if metric in self._overlap_cache:
            return self._overlap_cache[metric]
        gt, dt, pd, pg = self.gt, self.dt, self.pair_dt, self.pair_gt
        if metric == 'aos':
            out = _image_overlap(dt.bbox[pd] + self._box_offset, gt.bbox[pg], union=True)
        else:
            inter = self._bev_intersections()
            if metric == 'bev':
                a_dt = dt.dims[pd, 0] * dt.dims[pd, 2]
                a_gt = gt.dims[pg, 0] * gt.dims[pg, 2]
                # float32 areas, like the devkit's float32 kernel
                a_dt = a_dt.astype(np.float32).astype(np.float64)
                a_gt = a_gt.astype(np.float32).astype(np.float64)
                with np.errstate(divide='ignore', invalid='ignore'):
                    out = inter / (a_dt + a_gt - inter)
            else:
                y_dt, h_dt = dt.loc[pd, 1], dt.dims[pd, 1]
                y_gt, h_gt = gt.loc[pg, 1], gt.dims[pg, 1]
                iw = np.minimum(y_dt, y_gt) - np.maximum(y_dt - h_dt, y_gt - h_gt)
                inc = iw * inter
                vol_dt = dt.dims[pd, 0] * dt.dims[pd, 1] * dt.dims[pd, 2]
                vol_gt = gt.dims[pg, 0] * gt.dims[pg, 1] * gt.dims[pg, 2]
                with np.errstate(divide='ignore', invalid='ignore'):
                    out = np.where((inter > 0) & (iw > 0), inc / (vol_dt + vol_gt - inc), 0.0)
            out = out.astype(np.float32).astype(np.float64)
        self._overlap_cache[metric] = out
        return out

    def _bev_intersections(self) -> np.ndarray:
        """BEV intersection area of every pair (0 where the boxes' circles do not meet)."""
        if 'inter' in self._overlap_cache:
            return self._overlap_cache['inter']
        gt, dt, pd, pg = self.gt, self.dt, self.pair_dt, self.pair_gt
        # the devkit's BEV box: (x, z, l, w, ry); PyPI 1.0.3 turns detections by +0.01 rad
        dt_ry = dt.ry[pd] + self._yaw_offset
        dt_bev = np.stack([dt.loc[pd, 0], dt.loc[pd, 2], dt.dims[pd, 0], dt.dims[pd, 2], dt_ry], 1)
        gt_bev = np.stack(
            [gt.loc[pg, 0], gt.loc[pg, 2], gt.dims[pg, 0], gt.dims[pg, 2], gt.ry[pg]], axis=1
        )
        # rectangles lie inside circles of half their diagonal: skip pairs that cannot meet
        reach = 0.5 * (np.hypot(dt_bev[:, 2], dt_bev[:, 3]) + np.hypot(gt_bev[:, 2], gt_bev[:, 3]))
        near = np.hypot(dt_bev[:, 0] - gt_bev[:, 0], dt_bev[:, 1] - gt_bev[:, 1]) <= reach + 1e-3
        inter = np.zeros(len(pd))
        inter[near] = _bev_intersection(dt_bev[near], gt_bev[near])
        self._overlap_cache['inter'] = inter
        return inter

    # ---------------------------------------------------------------- ignore flags
    def _ignore_flags(
        self, cls: str, area: EvalArea, frames: Optional[np.ndarray]
    ) -> Tuple[np.ndarray, np.ndarray]:
        """The devkit's ``ignored_gt`` / ``ignored_det`` (0 counted, 1 ignored, -1 other)."""
        gt, dt = self.gt, self.dt
        cls_l = cls.lower()
        valid = np.where(gt.lower == cls_l, 1, -1)
        if cls in NEIGHBOUR_CLASS:
            valid = np.where(gt.lower == NEIGHBOUR_CLASS[cls], 0, valid)
        ignore = (
            (gt.occluded > MAX_OCCLUSION)
            | (gt.bbox[:, 3] - gt.bbox[:, 1] <= MIN_HEIGHT)
            | area.outside(gt.loc)
        )
        ign_gt = np.where(
            (valid == 1) & ~ignore, 0, np.where((valid == 0) | ((valid == 1) & ignore), 1, -1)
        )
        small = np.abs(dt.bbox[:, 3] - dt.bbox[:, 1]) < MIN_HEIGHT
        ign_dt = np.where(small | area.outside(dt.loc), 1, np.where(dt.lower == cls_l, 0, -1))
        if frames is not None:
            ign_gt = np.where(frames[gt.frame], ign_gt, -1)
            ign_dt = np.where(frames[dt.frame], ign_dt, -1)
        return ign_gt, ign_dt

    def _dontcare_covered(self, min_overlap: float) -> np.ndarray:
        """(D,) detections inside a DontCare region of their frame (overlap > min_overlap)."""
        gt, dt = self.gt, self.dt
        dc = np.flatnonzero(gt.name == 'DontCare')
        covered = np.zeros(len(dt.name), dtype=bool)
        if len(dc) == 0 or len(dt.name) == 0:
            return covered
        n_dc = np.bincount(gt.frame[dc], minlength=self.num_frames)
        dc_start = np.concatenate([[0], np.cumsum(n_dc)[:-1]])
        reps = n_dc[dt.frame]
        d = np.repeat(np.arange(len(dt.name)), reps)
        k = np.arange(len(d)) - np.repeat(np.cumsum(reps) - reps, reps)
        g = dc[dc_start[dt.frame[d]] + k]
        ov = _image_overlap(dt.bbox[d], gt.bbox[g], union=False)
        np.logical_or.at(covered, d[ov > min_overlap], True)
        return covered

    # ---------------------------------------------------------------- evaluation
    def evaluate(
        self,
        areas: Sequence[EvalArea] = (ENTIRE_AREA, DRIVING_CORRIDOR),
        metrics: Sequence[str] = METRICS,
        frames: Optional[np.ndarray] = None,
        classes: Sequence[str] = EVAL_CLASSES,
    ) -> Dict[str, float]:
        """Compute the figures.

        Args:
            areas: Areas to evaluate.
            metrics: Any of ``3d``, ``bev``, ``2d`` (image-box AP), ``aos``.
            frames: Optional (num_frames,) bool mask or index array of the frames to use.
            classes: A subset of :data:`EVAL_CLASSES`.

        Returns:
            Flat dict, per area key ``A`` and class ``C``: ``A/C_{3d,bev,2d,aos}_{R11,R40}`` (AP
            and AOS in percent, for the metrics asked for), ``A/C_num_gt`` (ground truth counted
            for recall); and the class means ``A/mAP_3d_R11``, ``A/mAP_bev_R11``,
            ``A/mAP_2d_R11``, ``A/mAOS_R11`` and their ``_R40`` twins.
        """
        for m in metrics:
            if m not in ALL_METRICS:
                raise ValueError(f'unknown metric {m!r}; choose from {ALL_METRICS}')
        for c in classes:
            if c not in EVAL_CLASSES:
                raise ValueError(f'unknown class {c!r}; choose from {EVAL_CLASSES}')
        if frames is not None:
            frames = np.asarray(frames)
            if frames.dtype != bool:
                mask = np.zeros(self.num_frames, dtype=bool)
                mask[frames] = True
                frames = mask
        results: Dict[str, float] = {}
        for area in areas:
            for cls in classes:
                ign_gt, ign_dt = self._ignore_flags(cls, area, frames)
                results[f'{area.key}/{cls}_num_gt'] = int((ign_gt == 0).sum())
                image_curves = None  # 2D AP and AOS come from the same image-box matching
                for metric in metrics:
                    min_ov = MIN_OVERLAP[metric][cls]
                    image = metric in ('2d', 'aos')
                    if image and image_curves is not None:
                        prec, aos = image_curves
                    else:
                        covered = (
                            self._dontcare_covered(min_ov)
                            if image
                            else np.zeros(len(ign_dt), dtype=bool)
                        )
                        prec, aos = _precision_curve(
                            self.overlaps('aos' if image else metric),
                            self.pair_dt,
                            self.pair_gt,
                            min_ov,
                            ign_gt,
                            ign_dt,
                            self.gt,
                            self.dt,
                            covered,
                            with_aos=image,
                        )
                        if image:
                            image_curves = prec, aos
                    curve = aos if metric == 'aos' else prec
                    results[f'{area.key}/{cls}_{metric}_R11'] = _ap11(curve)
                    results[f'{area.key}/{cls}_{metric}_R40'] = _ap40(curve)
            for metric, name in MEAN_NAMES.items():
                if metric not in metrics:
                    continue
                for r in ('R11', 'R40'):
                    values = [results[f'{area.key}/{c}_{metric}_{r}'] for c in classes]
                    total = 0.0
                    for v in values:
                        total = total + v
                    results[f'{area.key}/{name}_{r}'] = total / len(values)
        return results


def _ap11(curve: np.ndarray) -> float:
    """The devkit's ``get_m_ap``: every 4th of the 41 points, in percent."""
    total = 0.0
    for i in range(0, NUM_SAMPLE_POINTS, 4):
        total = total + curve[i]
    return float(total / 11 * 100)


def _ap40(curve: np.ndarray) -> float:
    """The devkit's ``get_m_ap_r40``: points 1..40, in percent."""
    total = 0.0
    for i in range(1, NUM_SAMPLE_POINTS):
        total = total + curve[i]
    return float(total / 40 * 100)


def _score_thresholds(scores: np.ndarray, num_gt: int) -> np.ndarray:
    """The devkit's ``get_thresholds``: scores of true positives at the 41 recall levels."""
    scores = np.sort(scores)[::-1]
    current = 0
    out = []
    last = len(scores) - 1
    for i, score in enumerate(scores.tolist()):
        l_recall = (i + 1) / num_gt
        r_recall = (i + 2) / num_gt if i < last else l_recall
        if (r_recall - current) < (current - l_recall) and i < last:
            continue
        out.append(score)
        current += 1 / (NUM_SAMPLE_POINTS - 1.0)
    return np.array(out, dtype=np.float64)


def _local_index(
    global_idx: np.ndarray, frame_of: np.ndarray, active_of_frame: np.ndarray
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct boxes among ``global_idx`` with their active-frame row and rank in the frame.

    Boxes are stored frame by frame in file order, so sorting global indices keeps both.
    """
    uniq = np.unique(global_idx)
    row = active_of_frame[frame_of[uniq]]
    first = np.searchsorted(row, row, side='left')
    return uniq, row, np.arange(len(uniq)) - first


def _precision_curve(
    overlap: np.ndarray,
    pair_dt: np.ndarray,
    pair_gt: np.ndarray,
    min_overlap: float,
    ign_gt: np.ndarray,
    ign_dt: np.ndarray,
    gt: _Boxes,
    dt: _Boxes,
    covered: np.ndarray,
    with_aos: bool,
) -> Tuple[np.ndarray, np.ndarray]:
    """Precision (and orientation similarity) at the devkit's 41 score thresholds.

    Returns:
        ``(precision, aos)``, each (41,), already made non-increasing like the devkit does.
    """
    zeros = np.zeros(NUM_SAMPLE_POINTS)
    cand = (overlap > min_overlap) & (ign_dt[pair_dt] != -1) & (ign_gt[pair_gt] != -1)
    cd, cg, cov = pair_dt[cand], pair_gt[cand], overlap[cand]
    num_gt = int((ign_gt == 0).sum())
    if len(cd) == 0 or num_gt == 0:
        return zeros, zeros.copy()

    # --- padded per-frame problems, only for frames with at least one candidate pair
    active_frames, pair_row = np.unique(dt.frame[cd], return_inverse=True)
    n_rows = len(active_frames)
    active_of_frame = np.full(max(gt.frame.max(initial=0), dt.frame.max(initial=0)) + 1, -1)
    active_of_frame[active_frames] = np.arange(n_rows)
    ud, ud_row, ud_rank = _local_index(cd, dt.frame, active_of_frame)
    ug, ug_row, ug_rank = _local_index(cg, gt.frame, active_of_frame)
    n_d, n_g = int(ud_rank.max()) + 1, int(ug_rank.max()) + 1
    d_loc = ud_rank[np.searchsorted(ud, cd)]
    g_loc = ug_rank[np.searchsorted(ug, cg)]
    is_cand = np.zeros((n_rows, n_d, n_g), dtype=bool)
    is_cand[pair_row, d_loc, g_loc] = True
    ov = np.full((n_rows, n_d, n_g), -np.inf)
    ov[pair_row, d_loc, g_loc] = cov
    score = np.full((n_rows, n_d), -np.inf)
    score[ud_row, ud_rank] = dt.score[ud]
    dflag = np.full((n_rows, n_d), -1)
    dflag[ud_row, ud_rank] = ign_dt[ud]
    d_counted = np.zeros((n_rows, n_d), dtype=bool)  # counts as FP when unassigned
    d_counted[ud_row, ud_rank] = (ign_dt[ud] == 0) & ~covered[ud]
    d_alpha = np.zeros((n_rows, n_d))
    d_alpha[ud_row, ud_rank] = dt.alpha[ud]
    gflag = np.full((n_rows, n_g), -1)
    gflag[ug_row, ug_rank] = ign_gt[ug]
    g_alpha = np.zeros((n_rows, n_g))
    g_alpha[ug_row, ug_rank] = gt.alpha[ug]
    rows = np.arange(n_rows)

    # --- pass 1 (no score threshold): each ground truth takes its highest-scoring match
    assigned = np.zeros((n_rows, n_d), dtype=bool)
    tp_scores = []
    for g in range(n_g):
        m = is_cand[:, :, g] & ~assigned & (score > _NO_DETECTION)
        has = m.any(axis=1)
        j = np.where(m, score, -np.inf).argmax(axis=1)
        r, jr = rows[has], j[has]
        tp = (gflag[r, g] == 0) & (dflag[r, jr] == 0)
        tp_scores.append(score[r[tp], jr[tp]])
        assigned[r, jr] = True
    thresholds = _score_thresholds(np.concatenate(tp_scores), num_gt)
    n_t = len(thresholds)
    if n_t == 0:
        return zeros, zeros.copy()

    # --- pass 2: for every threshold, each ground truth takes its largest-overlap match among
    # the detections above it. A frame's outcome depends only on how many of its candidate
    # detections pass, so each distinct (frame, count) is solved once.
    n_pass = (score[:, :, None] >= thresholds[None, None, :]).sum(axis=1)  # (rows, T)
    order = np.argsort(-score, axis=1, kind='stable')
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(n_d)[None, :].repeat(n_rows, 0), axis=1)
    key = rows[:, None] * (n_d + 1) + n_pass
    uniq, inverse = np.unique(key, return_inverse=True)
    inverse = inverse.reshape(key.shape)
    s_row, s_count = uniq // (n_d + 1), uniq % (n_d + 1)
    eligible = rank[s_row] < s_count[:, None]
    s_dflag, s_ov, s_cand = dflag[s_row], ov[s_row], is_cand[s_row]
    n_s = len(uniq)
    s_rows = np.arange(n_s)
    taken = np.zeros((n_s, n_d), dtype=bool)
    s_tp = np.zeros(n_s)
    s_sim = np.zeros(n_s)
    for g in range(n_g):
        m = s_cand[:, :, g] & eligible & ~taken
        m0, m1 = m & (s_dflag == 0), m & (s_dflag == 1)
        has0, has1 = m0.any(axis=1), m1.any(axis=1)
        j = np.where(has0, np.where(m0, s_ov[:, :, g], -np.inf).argmax(axis=1), m1.argmax(axis=1))
        is_tp = has0 & (gflag[s_row, g] == 0)
        s_tp += is_tp
        if with_aos:
            delta = g_alpha[s_row, g] - d_alpha[s_row, j]
            s_sim += np.where(is_tp, (1.0 + np.cos(delta)) / 2.0, 0.0)
        has = has0 | has1
        taken[s_rows[has], j[has]] = True
    s_taken_counted = (taken & d_counted[s_row]).sum(axis=1)

    # --- totals per threshold
    counted_scores = np.sort(dt.score[(ign_dt == 0) & ~covered])
    n_counted = len(counted_scores) - np.searchsorted(counted_scores, thresholds, side='left')
    tp = s_tp[inverse].sum(axis=0)
    fp = n_counted - s_taken_counted[inverse].sum(axis=0)
    sim = s_sim[inverse].sum(axis=0)
    prec = zeros.copy()
    aos = zeros.copy()
    with np.errstate(divide='ignore', invalid='ignore'):
        prec[:n_t] = tp / (tp + fp)
        aos[:n_t] = sim / (tp + fp)
    # the devkit's precision[i] = max(precision[i:]), NaN propagating like np.max
    prec = np.maximum.accumulate(prec[::-1])[::-1]
    aos = np.maximum.accumulate(aos[::-1])[::-1]
    return prec, aos


def evaluate_annotations(
    gt_annos: Sequence[Annotation],
    dt_annos: Sequence[Annotation],
    areas: Sequence[EvalArea] = (ENTIRE_AREA, DRIVING_CORRIDOR),
    metrics: Sequence[str] = METRICS,
    devkit: str = DEFAULT_DEVKIT,
) -> Dict[str, float]:
    """VoD figures for aligned per-frame annotations; see :class:`VoDEvaluator`."""
    return VoDEvaluator(gt_annos, dt_annos, devkit=devkit).evaluate(areas=areas, metrics=metrics)


# --------------------------------------------------------------------------- label folders
def _label_files(folder: str, what: str) -> Dict[str, str]:
    """Frame id -> path of the ``*.txt`` files directly in ``folder``."""
    if not os.path.isdir(folder):
        raise InvalidInputError(f'{what} folder {folder} does not exist')
    files = {
        name[:-4]: os.path.join(folder, name)
        for name in os.listdir(folder)
        if name.endswith('.txt') and os.path.isfile(os.path.join(folder, name))
    }
    if not files:
        raise InvalidInputError(f'{what} folder {folder} contains no .txt label files')
    return files


def _warn_unknown(names: np.ndarray, what: str) -> int:
    lower = np.char.lower(names.astype(str)) if len(names) else names
    unknown = [
        n for n, low in zip(names.tolist(), np.asarray(lower).tolist()) if low not in _KNOWN_NAMES
    ]
    if unknown:
        examples = ', '.join(sorted(set(unknown))[:5])
        warnings.warn(
            f'{len(unknown)} {what} boxes have class names unknown to the VoD '
            f'benchmark ({examples}); they are never counted as any evaluated class',
            EvaluationWarning,
            stacklevel=3,
        )
    return len(unknown)


def evaluate_label_folders(
    gt_dir: str,
    pred_dir: str,
    frame_ids: Optional[Sequence[str]] = None,
    metrics: Sequence[str] = METRICS,
    devkit: str = DEFAULT_DEVKIT,
) -> Dict[str, Union[float, int]]:
    """Evaluate a folder of predicted KITTI label files against a ground-truth folder.

    Frames are the ground truth's ``*.txt`` files (or ``frame_ids``). A frame without a
    prediction file has no detections (warned, with the count); prediction files must carry the
    16th (score) column (files without it score 0, like the devkit, with a warning).

    Args:
        gt_dir: Folder of ground-truth ``label_2`` files.
        pred_dir: Folder of predicted label files with the same names.
        frame_ids: Optional subset of frame ids (file names without ``.txt``).
        metrics: Any of ``3d``, ``bev``, ``2d``, ``aos`` (:meth:`VoDEvaluator.evaluate`).
        devkit: ``'repository'`` (default) or ``'pypi-1.0.3'`` (:class:`VoDEvaluator`).

    Returns:
        The figures of :meth:`VoDEvaluator.evaluate` for both areas, plus ``num_frames``,
        ``num_gt_boxes``, ``num_pred_boxes``, ``num_missing_pred_files``,
        ``num_unknown_gt_names`` and ``num_unknown_pred_names``.

    Raises:
        InvalidInputError: Missing or empty folders, malformed lines (file and line number),
            NaN values, predictions for frames without ground truth, unknown ``frame_ids``.
    """
    check_devkit(devkit)
    gt_files = _label_files(gt_dir, 'ground-truth')
    pred_files = _label_files(pred_dir, 'prediction')
    if frame_ids is None:
        frames = sorted(gt_files)
    else:
        frames = [str(f) for f in frame_ids]
        missing_gt = [f for f in frames if f not in gt_files]
        if missing_gt:
            raise InvalidInputError(
                f'{len(missing_gt)} requested frames have no ground-truth '
                f'file in {gt_dir}, e.g. {missing_gt[:5]}'
            )
    orphans = sorted(set(pred_files) - set(gt_files))
    if orphans:
        raise InvalidInputError(
            f'{len(orphans)} prediction files in {pred_dir} have no ground-truth file in '
            f'{gt_dir}, e.g. {orphans[:5]}'
        )
    gt_annos, dt_annos = [], []
    missing, unscored = 0, 0
    for frame in track(frames, desc='eval: reading labels'):  # stderr, terminals only
        gt_annos.append(read_annotation(gt_files[frame])[0])
        if frame in pred_files:
            anno, has_score = read_annotation(pred_files[frame], prediction=True)
            unscored += int(len(anno['name']) > 0 and not has_score)
            dt_annos.append(anno)
        else:
            missing += 1
            dt_annos.append(empty_annotation())
    if missing:
        warnings.warn(
            f'{missing} of {len(frames)} frames have no prediction file in {pred_dir}; '
            f'they are evaluated as frames without detections',
            EvaluationWarning,
            stacklevel=2,
        )
    if unscored:
        warnings.warn(
            f'{unscored} prediction files in {pred_dir} have no score column; their '
            f'detections score 0',
            EvaluationWarning,
            stacklevel=2,
        )
    evaluator = VoDEvaluator(gt_annos, dt_annos, devkit=devkit)
    results: Dict[str, Union[float, int]] = dict(evaluator.evaluate(metrics=metrics))
    results.update(
        num_frames=len(frames),
        num_gt_boxes=int(len(evaluator.gt.name)),
        num_pred_boxes=int(len(evaluator.dt.name)),
        num_missing_pred_files=missing,
        num_unknown_gt_names=_warn_unknown(evaluator.gt.name, 'ground-truth'),
        num_unknown_pred_names=_warn_unknown(evaluator.dt.name, 'predicted'),
    )
    return results


def format_table(
    results: Dict[str, float],
    areas: Sequence[EvalArea] = (ENTIRE_AREA, DRIVING_CORRIDOR),
    classes: Sequence[str] = EVAL_CLASSES,
) -> str:
    """Render the figures of :func:`evaluate_label_folders` as a text table.

    2D AP columns are added when the figures hold them (``metrics`` with ``2d``).
    """
    with_2d = any(k.endswith(('_2d_R11', 'mAP_2d_R11')) for k in results)
    shown = [('3d', '3D AP'), ('bev', 'BEV AP')] + [('2d', '2D AP')] * with_2d + [('aos', 'AOS')]
    cols = [(m, r, t) for r in ('R11', 'R40') for m, t in shown]
    head = f'{"":<14}' + ''.join(f'{t:>9}' for _, _, t in cols) + f'{"GT":>7}'
    sub = f'{"":<14}' + ''.join(f'{r:>9}' for _, r, _ in cols)
    lines = []
    if 'num_frames' in results:
        lines.append(
            f'VoD evaluation: {results["num_frames"]} frames, '
            f'{results.get("num_gt_boxes", "?")} ground-truth and '
            f'{results.get("num_pred_boxes", "?")} predicted boxes'
        )
    for area in areas:
        if f'{area.key}/{classes[0]}_3d_R11' not in results:
            continue
        lines += ['', f'{area.title} ({area.key})', head, sub]
        for cls in classes:
            vals = ''.join(
                f'{results.get(f"{area.key}/{cls}_{m}_{r}", float("nan")):>9.2f}'
                for m, r, _ in cols
            )
            lines.append(f'{cls:<14}{vals}{results.get(f"{area.key}/{cls}_num_gt", 0):>7d}')
        vals = ''.join(
            f'{results.get(f"{area.key}/{MEAN_NAMES[m]}_{r}", float("nan")):>9.2f}'
            for m, r, _ in cols
        )
        lines.append(f'{"mean":<14}{vals}')
    return '\n'.join(lines)
