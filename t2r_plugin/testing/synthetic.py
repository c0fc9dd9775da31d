"""Synthetic inputs: a Talk2Radar set on disk with its info files, model inputs.

* :func:`write_synthetic_set`: a synthetic Talk2Radar dataset on disk (``t2r synth``) with its
  info files (``t2r create-data``), described by a :class:`SyntheticSet`;
* :func:`synthetic_frame`: a point cloud with one ground-truth car and its
  ``Det3DDataSample``, for detector-level tests;
* :func:`random_text_features` / :func:`with_new_padding`: encoded prompts for fusion tests.
"""

from __future__ import annotations

import hashlib
import os
import os.path as osp
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Sequence, Tuple, Union

if TYPE_CHECKING:  # pragma: no cover
    import torch
    from mmdet3d.structures import Det3DDataSample

    from t2r_plugin.models import TextFeatures

DEFAULT_SENSOR = 'radar_5frames'
#: Sub-folder of ``<root>/<sensor>/`` holding the one-prompt-per-frame info files.
RELEASE_INFO_DIR = 'release'


# --------------------------------------------------------------------------------------------
# synthetic Talk2Radar set on disk


@dataclass(frozen=True)
class SyntheticSet:
    """A synthetic Talk2Radar dataset written to disk, and its info files.

    The layout is the release's (:mod:`t2r_plugin.io.vod_release`): each sensor folder holds
    ``ImageSets/``, ``training/`` (train and val frames) and ``testing/`` (test frames, no
    ``label_2``).

    Attributes:
        root: Dataset root (``prompts.jsonl``, ``<sensor>/ImageSets/``, ``<sensor>/training/``,
            ``<sensor>/testing/``; ``ImageSets/`` too when written with ``root_imagesets``).
        sensor: The sensor folder the info files are for, e.g. ``radar_5frames``.
        seed: Generator seed: ``synthesize_frame(i, seed=seed)`` rebuilds frame ``i``.
        num_frames: Frames written (ids ``00000`` ...).
        prompts_per_frame: Prompts per frame asked of the generator (the manifest may hold
            fewer for scenes with fewer distinct referent sets).
        infos: ``{split: info file}`` of every manifest prompt, in ``<root>/<sensor>/``
            (where ``t2r create-data --out <root>/<sensor>`` writes them and the dataset
            configs look for them).
        release_infos: ``{split: info file}`` of each frame's first prompt only (the layout
            of the published Talk2Radar: ``prompt/<id>.txt`` and ``label_2/<id>.txt``), in
            ``<root>/<sensor>/release/``; empty when not written.
        summary: The generator's summary (counts per split, class and tag; see
            ``generate_dataset``).
        sensors: Every sensor folder written (the same scenes), ``sensor`` first.
        write_infos: Whether the info files were written (``copy_to`` does the same).
        prompts: False for the View-of-Delft layout without prompts (``t2r synth
            --no-prompts``: ``label_2`` with every object, no ``prompt/``, no manifest); its
            ``infos`` are then ``vod_infos_<split>.pkl`` (``t2r create-data --no-prompts``).
    """

    root: str
    sensor: str
    seed: int
    num_frames: int
    prompts_per_frame: int
    infos: Dict[str, str]
    release_infos: Dict[str, str] = field(default_factory=dict)
    summary: Dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    sensors: Tuple[str, ...] = ()
    write_infos: bool = True
    prompts: bool = True

    def frame_dir(self, kind: str, part: str = 'training', sensor: Optional[str] = None) -> str:
        """``<root>/<sensor>/<part>/<kind>``, e.g. ``kind='calib'``, ``part='testing'``."""
        return osp.join(self.root, sensor or self.sensor, part, kind)

    def split_file(self, split: str, sensor: Optional[str] = None) -> str:
        """``<root>/<sensor>/ImageSets/<split>.txt``, where the release keeps it."""
        return osp.join(self.root, sensor or self.sensor, 'ImageSets', f'{split}.txt')

    def split_ids(self, split: str) -> List[str]:
        """The frame ids of a split, in the order of its split file."""
        with open(self.split_file(split)) as f:
            return f.read().split()

    def fingerprint(self) -> Dict[str, str]:
        """``{path relative to root: sha256 of its bytes}`` of every file under ``root``."""
        out = {}
        for dirpath, _, names in os.walk(self.root):
            for name in names:
                path = osp.join(dirpath, name)
                with open(path, 'rb') as f:
                    out[osp.relpath(path, self.root)] = hashlib.sha256(f.read()).hexdigest()
        return out

    def copy_to(self, root: Union[str, Path]) -> 'SyntheticSet':
        """A copy of the dataset at ``root``, for a test that changes or corrupts files.

        The info files are written anew by the converter, so that their
        ``metainfo.data_root`` is the copy.
        """
        root = str(root)
        shutil.copytree(self.root, root)
        infos, release = _write_infos(
            root, self.sensor, bool(self.release_infos), self.write_infos, self.prompts
        )
        return replace(self, root=root, infos=infos, release_infos=release)


def write_synthetic_set(
    root: Union[str, Path],
    num_frames: int,
    seed: int = 0,
    sensor: str = DEFAULT_SENSOR,
    prompts_per_frame: int = 3,
    release_infos: bool = False,
    sensors: Optional[Sequence[str]] = None,
    root_imagesets: bool = False,
    write_infos: bool = True,
    prompts: bool = True,
    prompt_sampling: str = 'random',
) -> SyntheticSet:
    """Write a synthetic Talk2Radar dataset in the release layout and its info files.

    What ``t2r synth`` followed by ``t2r create-data --out <root>/<sensor>`` writes.

    Args:
        root: Dataset root to create.
        num_frames: Frames to generate (>= 1).
        seed: Generator seed (the same seed gives byte-identical files).
        sensor: Sensor folder the info files are for (``radar``, ``radar_3_scans``,
            ``radar_5frames``, ``radar_5_scans``, ``lidar``).
        prompts_per_frame: Prompts per frame in the manifest.
        release_infos: Also write the one-prompt-per-frame info files of the release layout
            (see :attr:`SyntheticSet.release_infos`).
        sensors: Further sensor folders of the same scenes (``sensor`` is always written).
        root_imagesets: Also write the split files to ``<root>/ImageSets/``.
        write_infos: Write the info files (False: the release tree only, ``infos`` empty).
        prompts: False: the VoD layout without prompts and its ``vod_infos_<split>.pkl``
            (``t2r synth --no-prompts``, ``t2r create-data --no-prompts``); the same seed gives
            the same scenes as with prompts.
        prompt_sampling: ``'random'`` or ``'contrastive'`` (``t2r synth --prompt-sampling``).

    Returns:
        The :class:`SyntheticSet`.
    """
    from t2r_plugin.datasets.synthetic import generate_dataset

    root = str(root)
    names = [sensor] + [s for s in (sensors or ()) if s != sensor]
    summary = generate_dataset(
        root,
        num_frames,
        seed=seed,
        prompts_per_frame=prompts_per_frame,
        sensors=names,
        root_imagesets=root_imagesets,
        prompts=prompts,
        prompt_sampling=prompt_sampling,
    )
    infos, release = _write_infos(root, sensor, release_infos, write_infos, prompts)
    return SyntheticSet(
        root=root,
        sensor=sensor,
        seed=seed,
        num_frames=num_frames,
        prompts_per_frame=prompts_per_frame,
        infos=infos,
        release_infos=release,
        summary=summary,
        sensors=tuple(names),
        write_infos=write_infos,
        prompts=prompts,
    )


def _write_infos(
    root: str, sensor: str, release_infos: bool, write_infos: bool = True, prompts: bool = True
) -> Tuple[Dict[str, str], Dict[str, str]]:
    """Write the info files of the manifest and, optionally, of the release layout.

    The converter reads the release layout (``prompt/``, ``label_2/``) when the root has no
    ``prompts.jsonl``; the manifest is put aside while it does. Without prompts: the VoD infos.
    """
    from t2r_plugin.datasets.vod_converter import create_info_files

    if not write_infos:
        return {}, {}
    out_dir = osp.join(root, sensor)
    if not prompts:
        return create_info_files(root, sensor, out_dir, with_prompts=False), {}
    release: Dict[str, str] = {}
    if release_infos:
        manifest = osp.join(root, 'prompts.jsonl')
        hidden = manifest + '.hidden'
        os.replace(manifest, hidden)
        try:
            release = create_info_files(root, sensor, osp.join(out_dir, RELEASE_INFO_DIR))
        finally:
            os.replace(hidden, manifest)
    return create_info_files(root, sensor, out_dir), release


# --------------------------------------------------------------------------------------------
# model inputs


def synthetic_frame(
    point_cloud_range: Sequence[float],
    num_features: int,
    *,
    prompt: Optional[str] = None,
    seed: int = 0,
    label: int = 0,
    box_dim: int = 7,
    num_points: int = 800,
    cluster_points: int = 200,
) -> Tuple['torch.Tensor', 'Det3DDataSample']:
    """Uniform random points in a range plus a dense cluster on one ground-truth car box.

    Args:
        point_cloud_range: (x0, y0, z0, x1, y1, z1) in metres; the box sits at the centre of
            the BEV range, its bottom 1.6 m below the sensor.
        num_features: Features per point (x, y, z first; the others uniform in [0, 1)).
        prompt: Written to the sample's ``metainfo['prompt']`` (with ``prompt_id``
            ``'<seed>_0'``) when given.
        seed: Seed of the points' generator; also the sample's ``sample_idx``.
        label: Class index of the box.
        box_dim: 7 (x, y, z, l, w, h, yaw) or 9 (adds a (vx, vy) velocity of (1, 0) m/s, as
            nuScenes-trained heads regress it).
        num_points: Background points.
        cluster_points: Points inside the box.

    Returns:
        ``points`` (num_points + cluster_points, num_features) float32 and the
        ``Det3DDataSample`` with ``gt_instances_3d`` (one ``LiDARInstance3DBoxes``, label).
    """
    import torch
    from mmdet3d.structures import Det3DDataSample, LiDARInstance3DBoxes
    from mmengine.structures import InstanceData

    gen = torch.Generator().manual_seed(seed)
    lo, hi = torch.tensor(point_cloud_range[:3]), torch.tensor(point_cloud_range[3:])
    pts = torch.rand(num_points, 3, generator=gen) * (hi - lo) + lo
    centre = torch.tensor([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, -1.6])
    size = torch.tensor([4.0, 1.8, 1.6])
    cluster = centre + (torch.rand(cluster_points, 3, generator=gen) - 0.5) * size
    cluster[:, 2] += size[2] / 2  # boxes are bottom-centred
    xyz = torch.cat([pts, cluster])
    points = torch.cat([xyz, torch.rand(xyz.shape[0], num_features - 3, generator=gen)], dim=1)
    box = torch.cat([centre, size, torch.tensor([0.3, 1.0, 0.0])[: box_dim - 6]])
    gt = InstanceData()
    gt.bboxes_3d = LiDARInstance3DBoxes(box[None], box_dim=box_dim)
    gt.labels_3d = torch.tensor([label])
    sample = Det3DDataSample()
    sample.gt_instances_3d = gt
    sample.set_metainfo(dict(box_type_3d=LiDARInstance3DBoxes, sample_idx=seed))
    if prompt is not None:
        sample.set_metainfo(dict(prompt=prompt, prompt_id=f'{seed:05d}_0'))
    return points, sample


def random_text_features(
    batch: int, channels: int = 16, length: int = 8, seed: int = 0
) -> 'TextFeatures':
    """Random token features with a real padding layout, as a text encoder returns them.

    Row ``i`` has ``length - i % (length - 1)`` valid tokens followed by padding.

    Returns:
        ``TextFeatures`` with tokens (batch, length, channels), mask (batch, length) and the
        mean over all positions as the pooled vector (batch, channels).
    """
    import torch

    from t2r_plugin.models import TextFeatures

    gen = torch.Generator().manual_seed(seed)
    tokens = torch.randn(batch, length, channels, generator=gen)
    valid = torch.tensor([length - i % (length - 1) for i in range(batch)])
    mask = torch.arange(length)[None] < valid[:, None]
    return TextFeatures(tokens, mask, tokens.mean(1))


def with_new_padding(text: 'TextFeatures', seed: int = 1) -> 'TextFeatures':
    """The same valid tokens with other (large) values in the padded positions."""
    import torch

    from t2r_plugin.models import TextFeatures

    gen = torch.Generator().manual_seed(seed)
    noise = torch.randn(text.tokens.shape, generator=gen) * 100
    tokens = torch.where(text.mask[..., None], text.tokens, noise)
    return TextFeatures(tokens, text.mask, text.pooled)
