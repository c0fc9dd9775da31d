"""Helpers for the tests and benchmarks of t2r-plugin, in the manner of :mod:`mmdet3d.testing`.

Everything here builds real inputs for real modules; nothing stands in for the code under
test:

* :func:`write_synthetic_set`: a synthetic Talk2Radar dataset on disk (``t2r synth``) with its
  info files (``t2r create-data``), described by a :class:`SyntheticSet`;
* :func:`synthetic_frame`: a point cloud with one ground-truth car and its
  ``Det3DDataSample``, for detector-level tests;
* :func:`random_text_features` / :func:`with_new_padding`: encoded prompts for fusion tests;
* :func:`write_tiny_albert` / :func:`write_tiny_roberta`: tiny ALBERT / RoBERTa model folders
  (random weights, real tokenizers trained on the spot) that ``HFTextEncoder`` loads by path,
  and :func:`text_model_options` / :func:`use_text_model` to swap them into a paper config;
* config helpers: :func:`load_config`, :func:`model_point_features`,
  :func:`write_inheriting_config`, and grid shrinking for CPU tests
  (:func:`crop_point_cloud_range`, :func:`shrink_point_cloud_range`, :func:`set_pillar_size`);
* :func:`max_relative_per_offset`: the slow, obviously correct definition of GGF's
  Max-Relative aggregation that the fast one is tested and benchmarked against;
* :func:`random_label_frames` / :func:`write_label_folders`: VoD label folders that exercise
  every rule of the evaluation protocol; :func:`run_vod_devkit`: the official VoD evaluation
  on such folders, every figure it computes;
* :func:`single_thread` and :func:`assert_same_detections`.

Importing this module imports nothing heavy: torch, mmengine and mmdet3d are imported inside
the functions that need them.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import os.path as osp
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, Iterator, List, Optional, Sequence, Tuple, Union

if TYPE_CHECKING:  # pragma: no cover
    import torch
    from mmdet3d.structures import Det3DDataSample
    from mmengine.config import Config, ConfigDict

    from t2r_plugin.models import TextFeatures

__all__ = [
    'SyntheticSet',
    'write_synthetic_set',
    'synthetic_frame',
    'random_text_features',
    'with_new_padding',
    'TINY_TEXT_CORPUS',
    'write_tiny_albert',
    'write_tiny_roberta',
    'text_model_options',
    'use_text_model',
    'load_config',
    'model_point_features',
    'point_cloud_range',
    'box_code_size',
    'write_inheriting_config',
    'backbone_of',
    'crop_point_cloud_range',
    'shrink_point_cloud_range',
    'set_pillar_size',
    'short_run',
    'random_label_frames',
    'write_label_folders',
    'run_vod_devkit',
    'max_relative_per_offset',
    'single_thread',
    'assert_same_detections',
]

#: The paper's main radar setting; the synthetic generator writes it by default.
DEFAULT_SENSOR = 'radar_5frames'
#: Sub-folder of ``<root>/<sensor>/`` holding the one-prompt-per-frame info files.
RELEASE_INFO_DIR = 'release'

# --------------------------------------------------------------------------------------------
# synthetic Talk2Radar set on disk


@dataclass(frozen=True)
class SyntheticSet:
    """A synthetic Talk2Radar dataset written to disk, and its info files.

    The layout is the release's (:mod:`t2r_plugin.datasets.vod_io`): each sensor folder holds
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
    from t2r_plugin.datasets.converter import create_info_files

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


# --------------------------------------------------------------------------------------------
# tiny text models (the paper's ALBERT and the RoBERTa ablation, offline)

#: Prompts the tiny tokenizers are trained on: Talk2Radar-style words, so that tokenization
#: splits them into real sub-words.
TINY_TEXT_CORPUS = (
    'the car on the left moving away from us',
    'a pedestrian about 10 meters ahead of the ego vehicle',
    'cyclists approaching fast on the right side of the road at more than 5 m/s',
    'the stationary truck behind the parked car',
    'people walking slowly near the bicycle rack',
    'the closest moving car in front of us',
    'all cyclists riding away from the vehicle on the right',
    'a person standing still between 20 and 30 meters away',
    'the fast car approaching from the left lane',
    'pedestrians crossing the street in front of the ego car',
)


def _tiny_sizes(vocab_size: int, hidden: int, layers: int, max_positions: int) -> Dict[str, int]:
    return dict(
        vocab_size=vocab_size,
        hidden_size=hidden,
        num_hidden_layers=layers,
        num_attention_heads=2,
        intermediate_size=2 * hidden,
        max_position_embeddings=max_positions,
    )


def write_tiny_albert(
    folder: Union[str, Path], hidden: int = 32, layers: int = 2, vocab_size: int = 96, seed: int = 0
) -> Path:
    """Write a tiny ALBERT (random weights) with a real SentencePiece tokenizer.

    The tokenizer is a unigram SentencePiece model trained on `TINY_TEXT_CORPUS`, with ALBERT's
    special pieces (``<pad>`` 0, ``<unk>`` 1, ``[CLS]`` 2, ``[SEP]`` 3, ``[MASK]`` 4), saved as
    ``spiece.model`` and converted by transformers' ``AlbertTokenizer`` as for
    ``albert/albert-base-v2``; the model is ``AlbertModel(AlbertConfig(...))`` with a pooler.

    Args:
        folder: Folder to create (``config.json``, weights, ``spiece.model``, tokenizer files).
        hidden: Hidden width C_t.
        layers: Transformer layers.
        vocab_size: SentencePiece pieces (a soft limit for the small corpus).
        seed: Seed of the random weights.

    Returns:
        ``folder``, to use as ``model_name_or_path``.
    """
    import io

    import sentencepiece as spm
    import torch
    from transformers import AlbertConfig, AlbertModel, AlbertTokenizer

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    model = io.BytesIO()
    spm.SentencePieceTrainer.train(
        sentence_iterator=iter(TINY_TEXT_CORPUS),
        model_writer=model,
        vocab_size=vocab_size,
        model_type='unigram',
        pad_id=0,
        unk_id=1,
        bos_id=-1,
        eos_id=-1,
        control_symbols=['[CLS]', '[SEP]', '[MASK]'],
        hard_vocab_limit=False,
        num_threads=1,
        minloglevel=2,
    )
    (folder / 'spiece.model').write_bytes(model.getvalue())
    tokenizer = AlbertTokenizer.from_pretrained(str(folder))
    tokenizer.save_pretrained(str(folder))
    torch.manual_seed(seed)
    config = AlbertConfig(
        embedding_size=16,
        pad_token_id=tokenizer.pad_token_id,
        **_tiny_sizes(len(tokenizer), hidden, layers, 64),
    )
    AlbertModel(config).save_pretrained(str(folder))
    return folder


def write_tiny_roberta(
    folder: Union[str, Path],
    hidden: int = 32,
    layers: int = 2,
    vocab_size: int = 320,
    seed: int = 0,
) -> Path:
    """Write a tiny RoBERTa (random weights) with a real byte-level BPE tokenizer.

    The BPE is trained with ``tokenizers`` on `TINY_TEXT_CORPUS` (256 byte symbols plus merges,
    RoBERTa's ``<s>`` 0, ``<pad>`` 1, ``</s>`` 2, ``<unk>`` 3, ``<mask>`` 4), written as
    ``vocab.json`` / ``merges.txt`` and loaded by transformers' ``RobertaTokenizer`` as for
    ``FacebookAI/roberta-base``; the model is ``RobertaModel(RobertaConfig(...))`` with a pooler.

    Args:
        folder: Folder to create.
        hidden: Hidden width C_t.
        layers: Transformer layers.
        vocab_size: BPE vocabulary size.
        seed: Seed of the random weights.

    Returns:
        ``folder``, to use as ``model_name_or_path``.
    """
    import torch
    from tokenizers import ByteLevelBPETokenizer
    from transformers import RobertaConfig, RobertaModel, RobertaTokenizer

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    bpe = ByteLevelBPETokenizer()
    bpe.train_from_iterator(
        list(TINY_TEXT_CORPUS),
        vocab_size=vocab_size,
        min_frequency=1,
        special_tokens=['<s>', '<pad>', '</s>', '<unk>', '<mask>'],
        show_progress=False,
    )
    bpe.save_model(str(folder))
    tokenizer = RobertaTokenizer.from_pretrained(str(folder))
    tokenizer.save_pretrained(str(folder))
    torch.manual_seed(seed)
    # RoBERTa numbers positions from pad_token_id + 1: 30 tokens need 32 position embeddings.
    config = RobertaConfig(
        pad_token_id=tokenizer.pad_token_id,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        **_tiny_sizes(len(tokenizer), hidden, layers, 64),
    )
    RobertaModel(config).save_pretrained(str(folder))
    return folder


def text_model_options(model_dir: Union[str, Path]) -> List[str]:
    """``--cfg-options`` that make a config's text encoder read ``model_dir``."""
    return [f'model.text_encoder.model_name_or_path={model_dir}']


def use_text_model(cfg: 'Config', model_dir: Union[str, Path]) -> 'Config':
    """Point the ``HFTextEncoder`` of a loaded config at ``model_dir`` (in place).

    What :func:`text_model_options` does on the command line; the way tests build the paper
    configs (ALBERT / RoBERTa by hub id) offline with a tiny model of the same family.

    Raises:
        ValueError: The config's text encoder is not an ``HFTextEncoder``.
    """
    enc = cfg.model.get('text_encoder')
    if enc is None or enc.get('type') != 'HFTextEncoder':
        raise ValueError(f'the config has no HFTextEncoder text encoder: {enc}')
    enc.model_name_or_path = str(model_dir)
    return cfg


# --------------------------------------------------------------------------------------------
# configs


def load_config(path: Union[str, Path]) -> 'Config':
    """``mmengine.Config`` of a config file (``_base_`` and ``mmdet3d::`` bases resolved)."""
    from mmengine.config import Config

    return Config.fromfile(str(path))


def model_point_features(model_cfg: 'ConfigDict') -> int:
    """Features per point that a detector config's voxel encoder takes.

    KITTI LiDAR 4, nuScenes LiDAR 5, Talk2Radar radar 7.
    """
    enc = model_cfg.get('voxel_encoder') or model_cfg.get('pts_voxel_encoder')
    if enc.type == 'PillarFeatureNet':
        return enc.in_channels
    mid = model_cfg.get('middle_encoder') or model_cfg.get('pts_middle_encoder')
    return mid.in_channels


def point_cloud_range(model_cfg: 'ConfigDict') -> List[float]:
    """The voxelizer's (x0, y0, z0, x1, y1, z1) of a detector config, in metres."""
    return list(model_cfg.data_preprocessor.voxel_layer.point_cloud_range)


def box_code_size(model_cfg: 'ConfigDict') -> int:
    """Box parameters the head regresses: 7, or 9 with a velocity."""
    head = model_cfg.get('bbox_head', model_cfg.get('pts_bbox_head'))
    return head.get('bbox_coder', {}).get('code_size', 7)


def write_inheriting_config(directory: Union[str, Path], stock: str, extra: str = '') -> Path:
    """Write ``<directory>/inherit.py``, a user config inheriting ``mmdet3d::<stock>``.

    The config loads the plugin (``custom_imports``); ``extra`` config lines follow.
    """
    cfg_file = Path(directory) / 'inherit.py'
    cfg_file.write_text(
        f"_base_ = ['mmdet3d::{stock}']\n"
        "custom_imports = dict(imports=['t2r_plugin'], allow_failed_imports=False)\n" + extra
    )
    return cfg_file


def backbone_of(model: 'torch.nn.Module') -> 'torch.nn.Module':
    """The point backbone of a single-stage or multi-modality mmdet3d detector."""
    return model.backbone if hasattr(model, 'backbone') else model.pts_backbone


def short_run(
    cfg: 'Config', data_root: str, work_dir: str, iters: int, batch_size: int = 2
) -> 'Config':
    """Make a training config a short CPU run on a test set, in place.

    ``iters`` training iterations of ``batch_size`` samples with no validation during training
    (``runner.test()`` or ``runner.val()`` evaluate afterwards), no learning-rate schedule, no
    data-loading workers, a checkpoint only at the end, a log line per iteration.

    Args:
        cfg: The loaded config (``data_root`` goes through ``Talk2RadarRunner``).
        data_root: The test set's root.
        work_dir: Where the run writes.
        iters: Training iterations.
        batch_size: Training batch size.

    Returns:
        ``cfg``.
    """
    cfg.data_root = data_root
    for key in ('train_dataloader', 'val_dataloader', 'test_dataloader'):
        cfg[key].update(num_workers=0, persistent_workers=False)
    cfg.train_dataloader.batch_size = batch_size
    cfg.train_cfg = dict(type='IterBasedTrainLoop', max_iters=iters, val_interval=iters + 1000)
    cfg.param_scheduler = []
    cfg.default_hooks.checkpoint = dict(type='CheckpointHook', interval=iters + 1000)
    cfg.default_hooks.visualization = dict(type='Det3DVisualizationHook')
    cfg.log_processor = dict(type='LogProcessor', window_size=1, by_epoch=False)
    cfg.work_dir = str(work_dir)
    return cfg


def _grid(pcr: Sequence[float], voxel: Sequence[float]) -> Tuple[int, int, int]:
    return tuple(int(round((pcr[i + 3] - pcr[i]) / voxel[i])) for i in range(3))


def crop_point_cloud_range(
    model_cfg: 'ConfigDict', crop: Sequence[float], fast_test: bool = False
) -> List[float]:
    """Shrink the x/y range of a detector config in place, for CPU tests.

    Stock KITTI / nuScenes ranges give BEV grids of 432 x 496 to 1440 x 1440 cells, tens of
    seconds per training step on two CPU cores. The crop keeps every module, voxel size,
    channel count and code path, and re-derives what depends on the range: the pillar
    scatter's and sparse encoder's grid shapes, anchor ranges, CenterPoint's grid size and
    ``pc_range``.

    Args:
        model_cfg: ``cfg.model`` of a voxel / pillar detector (plain or ``pts_`` keys).
        crop: New (x0, y0, x1, y1) in metres; sizes should be multiples of voxel size x 8
            (the backbone strides). z stays as it is.
        fast_test: Also lower the test-time score thresholds to 0, so that an untrained model
            outputs boxes to compare.

    Returns:
        The new point-cloud range (x0, y0, z0, x1, y1, z1).
    """
    vl = model_cfg.data_preprocessor.voxel_layer
    voxel = list(vl.voxel_size)
    old = list(vl.get('point_cloud_range') or model_cfg.train_cfg.pts.point_cloud_range)
    pcr = [crop[0], crop[1], old[2], crop[2], crop[3], old[5]]
    nx, ny, nz = _grid(pcr, voxel)
    vl.point_cloud_range = pcr
    for key in ('voxel_encoder', 'pts_voxel_encoder'):
        if key in model_cfg and 'point_cloud_range' in model_cfg[key]:
            model_cfg[key].point_cloud_range = pcr
    for key in ('middle_encoder', 'pts_middle_encoder'):
        if key not in model_cfg:
            continue
        enc = model_cfg[key]
        if enc.type == 'PointPillarsScatter':
            enc.output_shape = [ny, nx]
        elif enc.type == 'SparseEncoder':
            enc.sparse_shape = [nz + 1, ny, nx]
    head = model_cfg.get('bbox_head') or model_cfg.get('pts_bbox_head')
    if 'anchor_generator' in head:
        head.anchor_generator.ranges = [
            [pcr[0], pcr[1], r[2], pcr[3], pcr[4], r[5]] for r in head.anchor_generator.ranges
        ]
    if 'bbox_coder' in head and 'pc_range' in head.bbox_coder:
        head.bbox_coder.pc_range = pcr[:2]
        # CenterPoint's top-k cannot ask for more centres than the cropped heatmap has.
        head.bbox_coder.max_num = 100
    if 'pts' in model_cfg.get('train_cfg', {}):
        model_cfg.train_cfg.pts.point_cloud_range = pcr
        model_cfg.train_cfg.pts.grid_size = [nx, ny, nz]
    if 'pts' in model_cfg.get('test_cfg', {}):
        model_cfg.test_cfg.pts.pc_range = pcr[:2]
    if fast_test:
        if 'pts' in model_cfg.test_cfg:
            model_cfg.test_cfg.pts.score_threshold = 0.0
            head.bbox_coder.score_threshold = 0.0
        else:
            model_cfg.test_cfg.score_thr = 0.0
    return pcr


def shrink_point_cloud_range(model_cfg: 'ConfigDict', factor: int) -> List[float]:
    """Divide the x/y range of a detector config by ``factor`` in place.

    The voxel size stays; see :func:`crop_point_cloud_range` for what is re-derived. Choose
    ``factor`` so that every stride's feature map stays even.

    Returns:
        The new point-cloud range.
    """
    pcr = point_cloud_range(model_cfg)
    return crop_point_cloud_range(
        model_cfg, [pcr[0] / factor, pcr[1] / factor, pcr[3] / factor, pcr[4] / factor]
    )


def set_pillar_size(model_cfg: 'ConfigDict', pillar: float) -> 'ConfigDict':
    """Set the pillar size of a PointPillars-style config in place.

    Pillars become ``pillar`` x ``pillar`` m (same range and pillar height), and the scatter
    grid is derived from them: coarser pillars for CPU tests.

    Raises:
        ValueError: The grid does not divide by the backbone strides (8).
    """
    vl = model_cfg.data_preprocessor.voxel_layer
    pcr = [float(v) for v in vl.point_cloud_range]
    voxel_size = [pillar, pillar, float(vl.voxel_size[2])]
    nx, ny, _ = _grid(pcr, voxel_size)
    if nx % 8 or ny % 8:
        raise ValueError(f'a {nx} x {ny} grid does not divide by the backbone strides (8)')
    vl.voxel_size = voxel_size
    model_cfg.voxel_encoder.voxel_size = voxel_size
    model_cfg.middle_encoder.output_shape = [ny, nx]
    return model_cfg


# --------------------------------------------------------------------------------------------
# VoD label folders (KITTI label lines) for the evaluation

_VOD_GT_CLASSES = [
    'Car',
    'Pedestrian',
    'Cyclist',
    'Van',
    'Person_sitting',
    'DontCare',
    'truck',
    'bicycle',
    'rider',
]
_VOD_GT_WEIGHTS = [0.3, 0.22, 0.18, 0.07, 0.05, 0.06, 0.04, 0.04, 0.04]
_VOD_DIMS = {  # (l, h, w) ranges
    'Car': ((3.4, 4.8), (1.4, 1.8), (1.6, 2.0)),
    'Van': ((4.5, 5.5), (1.9, 2.3), (1.8, 2.1)),
    'truck': ((6.0, 9.0), (2.5, 3.5), (2.3, 2.6)),
    'Pedestrian': ((0.4, 0.9), (1.5, 1.9), (0.4, 0.8)),
    'Person_sitting': ((0.6, 1.0), (1.0, 1.3), (0.5, 0.8)),
    'Cyclist': ((1.5, 2.0), (1.5, 1.9), (0.5, 0.8)),
    'bicycle': ((1.5, 1.9), (1.0, 1.2), (0.4, 0.6)),
    'rider': ((0.5, 0.9), (1.4, 1.8), (0.4, 0.7)),
}


def _label_line(name, trunc, occ, alpha, bbox, dims, loc, ry, score=None) -> str:
    """One KITTI label line; ``dims`` is (length, height, width), written as h, w, l."""
    length, height, width = dims
    fields = (
        [name, f'{trunc:.2f}', str(int(occ)), f'{alpha:.2f}']
        + [f'{v:.2f}' for v in bbox]
        + [f'{height:.2f}', f'{width:.2f}', f'{length:.2f}']
        + [f'{v:.2f}' for v in loc]
        + [f'{ry:.2f}']
    )
    if score is not None:
        fields.append(f'{score:.3f}')
    return ' '.join(fields)


def _random_image_box(rng) -> List[float]:
    x1 = rng.uniform(0, 1800)
    width = rng.uniform(15, 250)
    r = rng.random()
    height = rng.uniform(10, 39.5) if r < 0.12 else 40.0 if r < 0.16 else rng.uniform(41, 320)
    y1 = rng.uniform(0, 1216 - height)
    return [x1, y1, x1 + width, y1 + height]


def _random_gt_object(rng) -> dict:
    import numpy as np

    name = str(rng.choice(_VOD_GT_CLASSES, p=_VOD_GT_WEIGHTS))
    bbox = _random_image_box(rng)
    if name == 'DontCare':
        return dict(
            name=name,
            trunc=-1,
            occ=-1,
            alpha=-10,
            bbox=bbox,
            dims=(-1, -1, -1),
            loc=(-1000, -1000, -1000),
            ry=-10,
        )
    dims = tuple(rng.uniform(*r) for r in _VOD_DIMS[name])
    x = rng.uniform(-4.5, 4.5) if rng.random() < 0.6 else rng.uniform(-14, 14)
    z = rng.uniform(2, 24) if rng.random() < 0.6 else rng.uniform(20, 50)
    loc = (x, rng.uniform(1.0, 2.2), z)
    occ = rng.choice([0, 1, 2, 3, 4, 5], p=[0.5, 0.2, 0.12, 0.06, 0.06, 0.06])
    ry = rng.uniform(-np.pi, np.pi)
    alpha = ry - np.arctan2(x, z)
    return dict(
        name=name, trunc=rng.random(), occ=occ, alpha=alpha, bbox=bbox, dims=dims, loc=loc, ry=ry
    )


def _noisy_detection_of(rng, obj: dict, scale: float, wrong_class: float, small: float) -> dict:
    import numpy as np

    name = obj['name']
    r = rng.random()
    if r < wrong_class:
        name = str(rng.choice(['Car', 'Pedestrian', 'Cyclist']))
    elif r < wrong_class + 0.05 and name in ('Van', 'truck'):
        name = 'Car'
    elif r < wrong_class + 0.05 and name in ('Person_sitting', 'rider'):
        name = 'Pedestrian'
    elif r < wrong_class + 0.05 and name == 'bicycle':
        name = 'Cyclist'
    if name not in ('Car', 'Pedestrian', 'Cyclist'):
        name = 'Car'
    loc = np.array(obj['loc']) + rng.normal(0, scale, 3) * np.array([1.0, 0.3, 1.0])
    dims = np.abs(np.array(obj['dims']) * (1 + rng.normal(0, 0.12, 3))) + 0.05
    ry = obj['ry'] + rng.normal(0, 0.25) + (np.pi if rng.random() < 0.15 else 0.0)
    bbox = np.array(obj['bbox']) + rng.normal(0, 6 * scale, 4)
    if rng.random() < small:  # shrink under 40 px
        bbox[3] = bbox[1] + rng.uniform(5, 39)
    alpha = obj['alpha'] + rng.normal(0, 0.3) + (np.pi if rng.random() < 0.15 else 0.0)
    return dict(
        name=name,
        trunc=0.0,
        occ=0,
        alpha=alpha,
        bbox=list(bbox),
        dims=tuple(dims),
        loc=tuple(loc),
        ry=ry,
        score=round(rng.random(), 2),
    )


def _random_false_positive(rng) -> dict:
    import numpy as np

    name = str(rng.choice(['Car', 'Pedestrian', 'Cyclist', 'truck']))
    d = _VOD_DIMS[name]
    dims = tuple(rng.uniform(*r) for r in d)
    loc = (rng.uniform(-15, 15), rng.uniform(1.0, 2.2), rng.uniform(1, 55))
    ry = rng.uniform(-np.pi, np.pi)
    return dict(
        name=name,
        trunc=0.0,
        occ=0,
        alpha=ry - np.arctan2(loc[0], loc[2]),
        bbox=_random_image_box(rng),
        dims=dims,
        loc=loc,
        ry=ry,
        score=round(rng.random(), 2),
    )


def random_label_frames(
    seed: int,
    num_frames: int,
    wrong_class: float = 0.1,
    small: float = 0.08,
    duplicate: float = 0.2,
) -> List[Tuple[List[str], List[str]]]:
    """Random VoD label frames that exercise every rule of the devkit's protocol.

    Ground truth mixes the benchmark classes with neighbour classes (Van, Person_sitting),
    other VoD classes and DontCare regions; boxes lie inside and outside the driving
    corridor, some image boxes are under / exactly 40 px, some objects are occluded beyond
    level 4. Predictions are noisy copies (rotated, shifted, resized, sometimes of the wrong
    or a neighbour class, sometimes duplicated so they overlap), pure false positives, and
    small or far boxes; scores are rounded to 2 decimals so that ties occur. Some frames have
    no ground truth, some no detections.

    Args:
        seed: Seed of the generator.
        num_frames: Frames to make.
        wrong_class: Probability that a detection of an object carries a random class.
        small: Probability that its image box is shrunk under 40 px.
        duplicate: Probability of a second, overlapping detection of the object.

    Returns:
        ``num_frames`` pairs (ground-truth label lines, prediction label lines with a 16th
        score column).
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(num_frames):
        n_gt = 0 if rng.random() < 0.1 else int(rng.integers(1, 9))
        gts = [_random_gt_object(rng) for _ in range(n_gt)]
        dets = []
        if rng.random() >= 0.1:
            for obj in gts:
                if obj['name'] == 'DontCare':
                    if rng.random() < 0.5:  # a detection inside the DontCare region
                        fp = _random_false_positive(rng)
                        b = obj['bbox']
                        fp['bbox'] = [b[0] + 1, b[1] + 1, b[2] - 1, b[3] - 1]
                        dets.append(fp)
                    continue
                if rng.random() < 0.75:
                    dets.append(
                        _noisy_detection_of(
                            rng, obj, rng.choice([0.1, 0.3, 0.6]), wrong_class, small
                        )
                    )
                    if rng.random() < duplicate:  # an overlapping duplicate
                        dets.append(_noisy_detection_of(rng, obj, 0.3, wrong_class, small))
            dets += [_random_false_positive(rng) for _ in range(int(rng.poisson(2.0)))]
            rng.shuffle(dets)
        gt_lines = [
            _label_line(
                o['name'], o['trunc'], o['occ'], o['alpha'], o['bbox'], o['dims'], o['loc'], o['ry']
            )
            for o in gts
        ]
        dt_lines = [
            _label_line(
                o['name'],
                o['trunc'],
                o['occ'],
                o['alpha'],
                o['bbox'],
                o['dims'],
                o['loc'],
                o['ry'],
                o['score'],
            )
            for o in dets
        ]
        frames.append((gt_lines, dt_lines))
    return frames


def write_label_folders(root: str, frames, missing_pred_every: int = 0) -> Tuple[str, str]:
    """Write the frames of :func:`random_label_frames` as ``<root>/gt`` and ``<root>/pred``.

    Args:
        root: Folder to write into.
        frames: (ground-truth lines, prediction lines) per frame; files ``00000.txt`` ...
        missing_pred_every: When > 0, every ``missing_pred_every``-th prediction file is left
            out; otherwise frames without detections get an empty file.

    Returns:
        The ground-truth and prediction folders.
    """
    gt_dir, pred_dir = osp.join(root, 'gt'), osp.join(root, 'pred')
    os.makedirs(gt_dir, exist_ok=True)
    os.makedirs(pred_dir, exist_ok=True)
    for i, (gt_lines, dt_lines) in enumerate(frames):
        name = f'{i:05d}.txt'
        with open(osp.join(gt_dir, name), 'w') as f:
            f.write(''.join(line + '\n' for line in gt_lines))
        if missing_pred_every and i % missing_pred_every == 0:
            continue
        with open(osp.join(pred_dir, name), 'w') as f:
            f.write(''.join(line + '\n' for line in dt_lines))
    return gt_dir, pred_dir


#: Order of the figures that the devkit's ``do_eval`` returns.
_DEVKIT_DO_EVAL_FIELDS = ('2d', 'bev', '3d', 'aos', '2d_R40', 'bev_R40', '3d_R40', 'aos_R40')


def run_vod_devkit(gt_dir: str, pred_dir: str) -> Dict[str, float]:
    """Run the official VoD evaluation (PyPI ``vod-tudelft``) on two label folders.

    ``vod.evaluation.Evaluation(gt_dir).evaluate(pred_dir)`` runs as it is; its public result
    holds the 11-point 3D / BEV AP and AOS, and the other figures it computes alongside (2D
    AP, the 40-point figures) are read from its ``do_eval`` calls while it runs.

    Returns:
        ``{key: figure}`` in :mod:`t2r_plugin.evaluation.vod_eval`'s keys:
        ``{EAA,DCA}/{Car,Pedestrian,Cyclist}_{3d,bev,2d,aos}_{R11,R40}``.

    Raises:
        ImportError: ``vod-tudelft`` is not installed.
    """
    from vod.evaluation import Evaluation, kitti_official_evaluate

    captured = []
    real_do_eval = kitti_official_evaluate.do_eval

    def recording_do_eval(*args, **kwargs):
        out = real_do_eval(*args, **kwargs)
        captured.append(out)
        return out

    kitti_official_evaluate.do_eval = recording_do_eval
    try:
        official = Evaluation(test_annotation_file=gt_dir).evaluate(
            result_path=pred_dir, current_class=[0, 1, 2]
        )
    finally:
        kitti_official_evaluate.do_eval = real_do_eval
    if len(captured) != 2:  # entire area, then the driving corridor
        raise RuntimeError(f'the devkit called do_eval {len(captured)} times, expected 2')
    figures = {}
    for area, dev_area, out in (('EAA', 'entire_area', captured[0]), ('DCA', 'roi', captured[1])):
        arrays = dict(zip(_DEVKIT_DO_EVAL_FIELDS, out))
        for j, cls in enumerate(('Car', 'Pedestrian', 'Cyclist')):
            for metric in ('3d', 'bev', '2d', 'aos'):
                r11 = float(arrays[metric][j, 0, 1])
                if metric != '2d' and not _same_figure(
                    r11, official[dev_area][f'{cls}_{metric}_all']
                ):
                    raise RuntimeError(f'{area}/{cls}_{metric}: recorded R11 {r11} is not public')
                figures[f'{area}/{cls}_{metric}_R11'] = r11
                figures[f'{area}/{cls}_{metric}_R40'] = float(arrays[f'{metric}_R40'][j, 0, 1])
    return figures


def _same_figure(a: float, b: float) -> bool:
    return (a != a and b != b) or abs(a - b) <= 1e-9


# --------------------------------------------------------------------------------------------
# references and checks


def max_relative_per_offset(x: 'torch.Tensor', k: int) -> 'torch.Tensor':
    """Max-Relative aggregation by its definition: one full-tensor circular shift per offset.

    ``out_i = max(0, max_j (x_i - x_j))`` over the cells ``j`` reached by circular shifts of
    ``k, 2k, ...`` along H and along W, as the public T-RadarNet code computes it:
    ``O(H * W * (H + W) / k)`` time, ~3 autograd nodes per offset. The reference that
    :func:`t2r_plugin.models.max_relative_aggregate` is tested and benchmarked against.

    Args:
        x: Features (B, C, H, W).
        k: Offset step (>= 1).

    Returns:
        (B, C, H, W), the dtype of ``x``.
    """
    import torch

    _, _, h, w = x.shape
    out = x - x
    for s in range(k, h, k):
        out = torch.max(out, x - torch.cat([x[:, :, -s:, :], x[:, :, :-s, :]], dim=2))
    for s in range(k, w, k):
        out = torch.max(out, x - torch.cat([x[:, :, :, -s:], x[:, :, :, :-s]], dim=3))
    return out


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """One torch intra-op thread inside the block.

    On shared two-core machines two OpenMP threads per process contend with the other
    processes and spin-wait (a small detector training step measured 23 s with two threads
    and 2.3 s with one); and runs compared with each other, or with subprocesses started
    with one thread, must round their sums alike.
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def assert_same_detections(
    got: Any, want: Any, score_atol: float = 1e-5, box_rtol: float = 1e-4, box_atol: float = 1e-4
) -> None:
    """Assert that two ``pred_instances_3d`` hold the same detections, in any order.

    A batched and a single convolution differ by float rounding, which may swap detections
    of (nearly) equal scores; each detection of ``got`` is matched one to one with an unused
    detection of ``want`` of the same label, score and box.
    """
    import torch

    assert len(got.scores_3d) == len(want.scores_3d)
    boxes_w = want.bboxes_3d.tensor
    free = torch.ones(len(want.scores_3d), dtype=torch.bool)
    for label, score, box in zip(got.labels_3d, got.scores_3d, got.bboxes_3d.tensor):
        close = (box - boxes_w).abs() <= box_atol + box_rtol * boxes_w.abs()
        match = (
            free
            & (want.labels_3d == label)
            & ((want.scores_3d - score).abs() <= score_atol)
            & close.all(dim=1)
        )
        assert match.any(), f'no match for label {int(label)} score {float(score):.6f} {box}'
        free[int(match.nonzero()[0])] = False
