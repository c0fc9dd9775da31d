"""Text conditioning of any mmdet3d point-cloud detector, by config, without touching its code.

T-RadarNet's data flow
----------------------
T-RadarNet is ``TextConditioned3DDetector`` around mmdet3d's ``CenterPoint`` (config
``configs/_base_/models/t-radarnet_pillar016_second_dfpn_ggf_talk2radar.py``); shapes at the
paper's Radar5 settings::

    points (N, 7)                         radar returns: x, y, z [m], RCS, v_r, v_r_comp, time
      -> voxelize       Det3DDataPreprocessor(voxel=True): pillars of 0.16 x 0.16 x 5 m,
                        <= 10 points each (mmcv's hard voxelization)
      -> pillars        PillarFeatureNet -> (P, 64); PointPillarsScatter -> BEV (B, 64, 320, 320)
      -> SECOND         pts_backbone: stages (B, 64, 160, 160), (B, 128, 80, 80), (B, 256, 40, 40)
      -> GGF per stage  text_fusion = MultiStageFusion(GatedGraphFusion) with the prompt
                        features of text_encoder (HFTextEncoder: (B, 30, C_t)); same shapes
      -> Deformable FPN pts_neck: DCNv3 block per stage, upsample to stage 1, concat
                        -> (B, 192, 160, 160)
      -> CenterPoint    pts_bbox_head = CenterHeadNoVelocity (DCNSeparateHead): heatmaps and
         head           box regression on the 160 x 160 grid (0.32 m cells) -> 7-d boxes

Files (under ``t2r_plugin/models/``): ``text_encoders.py`` (prompt encoders),
``text_fusion/ggf.py`` and ``text_fusion/graph.py`` (GGF, Max-Relative aggregation),
``necks/deformable_fpn.py`` on ``necks/upsample_concat.py`` with the operators of
``layers/dcnv3.py``, ``heads/center_head.py`` with ``layers/deform_conv.py`` (``DCNAuto``:
the head's deformable convs, mmcv's kernel on CUDA and PyTorch sampling on the CPU), and this
module, which wires them into the stock
detector. Voxelization, pillar encoder, scatter and SECOND are mmdet3d's own.

How the conditioning works
--------------------------
``dict(type='TextConditioned3DDetector', detector_type='VoxelNet', text_encoder=..., fusion=...,
**the stock detector's keys)`` builds a subclass of the registered ``detector_type`` (made once
per base class) that

* encodes ``data_sample.metainfo['prompt']`` of every sample with ``text_encoder``, in
  ``loss``, ``predict`` and ``_forward``;
* applies ``fusion`` to the multi-scale outputs of the point backbone (``backbone`` for
  VoxelNet-style detectors, ``pts_backbone`` for MVX-style ones such as CenterPoint) before
  the neck, through a forward hook on that backbone, so the detector's own ``extract_feat``
  runs unchanged and its parameter names stay those of the stock model (stock checkpoints load).
  With ``fuse_at='backbone_input'`` it fuses the backbone's input BEV map instead (a forward
  pre-hook), for detectors whose backbone returns no BEV maps, e.g. mmdet3d's CenterFormer,
  whose ``DeformableDecoderRPN`` returns the transformer's centre queries.

`TextConditionedMixin.predict_prompts` runs one frame with K prompts: voxelization, voxel
encoder, middle encoder and backbone run once; fusion, neck and head run on a batch of K.
"""

from __future__ import annotations

import contextlib
import copy
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import torch
from mmdet3d.models.detectors import Base3DDetector
from mmdet3d.registry import MODELS
from mmdet3d.structures import Det3DDataSample
from torch import Tensor, nn

from t2r_plugin.errors import INFERENCE_HINT

from ..text_encoders import TextFeatures

#: Attribute names of the point backbone, in the order they are looked for.
BACKBONE_ATTRS = ('backbone', 'pts_backbone')
#: Detector attributes that hold the dense head, in the order they are looked up.
HEAD_ATTRS = ('pts_bbox_head', 'bbox_head')
#: Where the text fusion applies: the backbone's outputs (its stages) or its input BEV map.
FUSE_AT = ('backbone_outputs', 'backbone_input')


class _TextContext:
    """Prompt features of the batch being processed and which BEV map each prompt reads.

    Args:
        text: Features of K prompts.
        frame_index: ``(K,)`` long, the BEV map of each prompt; None: prompt i reads map i.
        prompts: The K prompts themselves (modules that read their words, e.g. the heatmap
            prior's word embeddings).
        inputs: The detector's inputs of the call (``points``, ...), one entry per frame, for
            modules that read the points themselves (the heatmap prior's radar motion map).
    """

    def __init__(
        self,
        text: TextFeatures,
        frame_index: Optional[Tensor],
        prompts: Optional[List[str]] = None,
        inputs: Optional[dict] = None,
    ) -> None:
        self.text = text
        self.frame_index = frame_index
        self.prompts = prompts
        self.inputs = inputs

    def points_per_prompt(self, key: str = 'points') -> Optional[List[Tensor]]:
        """The clouds ``inputs[key]`` of every prompt's frame (None without them)."""
        if self.inputs is None or self.inputs.get(key) is None:
            return None
        clouds = list(self.inputs[key])
        if self.frame_index is None:
            return clouds
        return [clouds[i] for i in self.frame_index.tolist()]

    def expanded(self) -> '_TextContext':
        """The same context with one frame per prompt (the point clouds indexed already)."""
        if self.frame_index is None:
            return self
        inputs = None
        if self.inputs is not None:
            inputs = {
                k: self.points_per_prompt(k)
                for k, v in self.inputs.items()
                if k.startswith('points') and isinstance(v, (list, tuple))
            }
        return _TextContext(self.text, None, self.prompts, inputs)


class TextConditionedMixin:
    """Adds a text encoder and a backbone-output fusion to an mmdet3d detector.

    Use through `build_text_conditioned_detector` (registered as
    ``TextConditioned3DDetector``), which mixes this class into the stock detector class.

    Args:
        text_encoder: Config of the prompt encoder (e.g. ``HFTextEncoder``).
        fusion: Config of the multi-stage fusion (e.g. ``MultiStageFusion`` of
            ``GatedGraphFusion``); ``in_channels`` defaults to the point backbone config's
            ``out_channels`` (``[in_channels]`` with ``fuse_at='backbone_input'``) and
            ``text_channels`` to the encoder's ``out_channels``.
        prompt_key: Metainfo key of the prompt in each data sample.
        fuse_at: ``'backbone_outputs'`` (the backbone's stages, before the neck) or
            ``'backbone_input'`` (the BEV map the backbone receives as its first argument).
        heatmap_prior: Optional config of a prompt-predicted bias added to the heatmap logits
            of a CenterPoint-style head (e.g. ``PromptHeatmapPrior``); ``in_channels``,
            ``num_classes`` and ``text_channels`` default to the head's input channels, its
            classes over all tasks and the encoder's width.
        referent_loss: Optional ``dict(loss_weight=w)``: in training, a binary cross-entropy
            on the (final) heatmap logits of a CenterPoint-style head at the centre cell of
            every referent (target 1) and every distractor (target 0: an object of the
            prompt's frame it does not refer to, ``Talk2RadarDataset(frame_distractors=True)``,
            :mod:`t2r_plugin.datasets.distractors`), in the object's class channel, averaged
            over the batch's objects and weighted by ``w`` (``loss_referents``). The focal
            loss hardly penalises a confident answer at a distractor; this loss scores the
            answer where the prompt's decision is made. Distractors are always taken out of the
            ground truth before the head's loss, with or without this loss.
        **kwargs: The stock detector's arguments.
    """

    def __init__(
        self,
        *args,
        text_encoder: dict,
        fusion: dict,
        prompt_key: str = 'prompt',
        fuse_at: str = 'backbone_outputs',
        heatmap_prior: Optional[dict] = None,
        referent_loss: Optional[dict] = None,
        **kwargs,
    ) -> None:
        if fuse_at not in FUSE_AT:
            raise ValueError(f'fuse_at must be one of {FUSE_AT}, got {fuse_at!r}')
        super().__init__(*args, **kwargs)
        self.backbone_attr = self._find_backbone_attr()
        self.prompt_key = prompt_key
        self.fuse_at = fuse_at
        self.text_encoder = MODELS.build(text_encoder)
        fusion = dict(fusion)
        if 'in_channels' not in fusion:
            backbone_cfg = kwargs.get(self.backbone_attr) or {}
            key = 'out_channels' if fuse_at == 'backbone_outputs' else 'in_channels'
            if key not in backbone_cfg:
                raise ValueError(
                    f'{type(self).__name__}: fusion.in_channels is not set and the '
                    f'{self.backbone_attr} config has no {key} to take it from'
                )
            channels = backbone_cfg[key]
            fusion['in_channels'] = list(channels) if key == 'out_channels' else [channels]
        fusion.setdefault('text_channels', self.text_encoder.out_channels)
        self.text_fusion = MODELS.build(fusion)
        self._text_context: Optional[_TextContext] = None
        backbone = getattr(self, self.backbone_attr)
        if fuse_at == 'backbone_outputs':
            backbone.register_forward_hook(self._fuse_backbone_outputs)
        else:
            backbone.register_forward_pre_hook(self._fuse_backbone_input)
        self.heatmap_prior = None
        if heatmap_prior is not None:
            self._build_heatmap_prior(dict(heatmap_prior))
        self.referent_loss_weight = 0.0
        self._kept_heatmaps = None
        if referent_loss is not None:
            self._build_referent_loss(dict(referent_loss))

    def _find_backbone_attr(self) -> str:
        """Name of the point-backbone attribute (the first of `BACKBONE_ATTRS` present)."""
        for name in BACKBONE_ATTRS:
            if isinstance(getattr(self, name, None), nn.Module):
                return name
        raise TypeError(
            f'{type(self).__name__}: text conditioning needs a point backbone '
            f'(one of the attributes {BACKBONE_ATTRS}); the detector has none'
        )

    def _center_head(self, option: str) -> nn.Module:
        """The CenterPoint-style head (per-task heatmaps) that ``option`` needs."""
        head = next(
            (getattr(self, a) for a in HEAD_ATTRS if isinstance(getattr(self, a, None), nn.Module)),
            None,
        )
        if head is None or not isinstance(getattr(head, 'num_classes', None), (list, tuple)):
            raise TypeError(
                f'{type(self).__name__}: {option} needs a CenterPoint-style head (one of the '
                f'attributes {HEAD_ATTRS} with per-task heatmaps); this detector has '
                f'{type(head).__name__ if head is not None else "no head"}'
            )
        return head

    def _build_referent_loss(self, cfg: dict) -> None:
        """Check ``referent_loss`` and keep the head's final heatmaps in training."""
        name = type(self).__name__
        weight = cfg.pop('loss_weight', 1.0)
        if cfg:
            raise ValueError(f'{name}: referent_loss takes only loss_weight, got {sorted(cfg)}')
        if not isinstance(weight, (int, float)) or weight < 0:
            raise ValueError(f'{name}: referent_loss.loss_weight must be >= 0, got {weight!r}')
        head = self._center_head('referent_loss')
        self._check_head_grid(head, 'referent_loss')
        self.referent_loss_weight = float(weight)
        self._referent_head = head
        # registered after the heatmap prior's hook: it sees the heatmaps with the prior added
        head.register_forward_hook(self._keep_heatmaps)

    def _check_head_grid(self, head: nn.Module, option: str) -> None:
        """Raise unless the head's ``train_cfg`` says where its grid lies.

        :meth:`_at_object_centres` reads it (``option``: what needs it, for the message).
        """
        train_cfg = getattr(head, 'train_cfg', None) or {}
        missing = [
            k for k in ('point_cloud_range', 'voxel_size', 'out_size_factor') if k not in train_cfg
        ]
        if missing:
            raise ValueError(
                f"{type(self).__name__}: {option} needs the head's train_cfg {missing}"
            )

    def _keep_heatmaps(self, module: nn.Module, args: tuple, output) -> None:
        """Forward hook of the head: in training, its first level's heatmaps for the loss."""
        if self.training:
            self._kept_heatmaps = torch.cat([levels[0]['heatmap'] for levels in output], dim=1)

    def _build_heatmap_prior(self, cfg: dict) -> None:
        """Build ``heatmap_prior`` and hook it onto the head's outputs."""
        name = type(self).__name__
        head = self._center_head('heatmap_prior')
        self._prior_task_classes = [int(n) for n in head.num_classes]
        cfg.setdefault('in_channels', getattr(head, 'in_channels', None))
        cfg.setdefault('num_classes', sum(self._prior_task_classes))
        cfg.setdefault('text_channels', self.text_encoder.out_channels)
        if cfg['num_classes'] != sum(self._prior_task_classes):
            raise ValueError(
                f'{name}: heatmap_prior.num_classes={cfg["num_classes"]} but the head has '
                f'{sum(self._prior_task_classes)} heatmap channels over its tasks'
            )
        self.heatmap_prior = MODELS.build(cfg)
        if getattr(self.heatmap_prior, 'gate_loss_weight', 0.0) > 0:
            self._check_head_grid(head, 'heatmap_prior.gate_loss_weight')
        self._prior_head = head
        self._prior_biases = None
        self._prior_bases = None
        self._prior_gate_logits = None
        self._prior_motion_observation = None
        head.register_forward_hook(self._add_heatmap_prior)

    def _add_heatmap_prior(self, module: nn.Module, args: tuple, output):
        """Forward hook of the head: every task's heatmap plus the prompt's prior.

        Args:
            module: The head.
            args: Its inputs; the first is the list of feature levels ``(K, C, H, W)``.
            output: mmdet3d's ``CenterHead`` outputs, indexed ``[task][level]``, each a dict
                holding ``'heatmap'`` ``(K, N_task, H, W)``.

        Returns:
            The outputs with the heatmaps replaced (new dicts; the other entries as they were).
        """
        ctx = self._text_context
        if ctx is None:
            raise RuntimeError(
                f'{type(self).__name__}: the head ran without prompts (heatmap_prior needs '
                f'them); wrap the call in `with model.text_conditioning(data_samples):`'
            )
        feats = args[0] if isinstance(args[0], (list, tuple)) else [args[0]]
        prior = self.heatmap_prior
        points = None
        if prior.motion_map is not None:
            points = ctx.points_per_prompt(prior.motion_points_key)
        # the head's own heatmap only for a prior that reads it (candidates, peak windows)
        reads_heatmap = bool(getattr(prior, 'reads_heatmap', False))
        biases, gate_logits = [], None
        for lvl, f in enumerate(feats):
            heatmap = None
            if reads_heatmap:
                heatmap = torch.cat([levels[lvl]['heatmap'] for levels in output], dim=1)
            biases.append(
                prior(f, ctx.text, ctx.prompts, points, heatmap).split(
                    self._prior_task_classes, dim=1
                )
            )
            if lvl == 0:  # the level the prior's losses score
                gate_logits = getattr(prior, 'last_gate_logits', None)
                observation = getattr(prior, 'last_motion_observation', None)
            prior.last_gate_logits = None  # no graph kept on the module (deepcopy, EMA)
            prior.last_motion_observation = None
        if self.training:  # for the prior's own losses and the head's before it (`_prior_losses`)
            self._prior_biases = biases
            self._prior_gate_logits = gate_logits
            self._prior_motion_observation = observation
            self._prior_bases = [levels[0]['heatmap'] for levels in output]
        # with detach_head the sum's losses train the prior only (the head: its loss before it)
        detach = self.training and bool(getattr(prior, 'detach_head', False))
        return type(output)(
            [
                dict(
                    d,
                    heatmap=(d['heatmap'].detach() if detach else d['heatmap']) + biases[lvl][task],
                )
                for lvl, d in enumerate(levels)
            ]
            for task, levels in enumerate(output)
        )

    # ------------------------------------------------------------------ prompts → features
    def prompts_of(self, batch_data_samples: Sequence[Det3DDataSample]) -> List[str]:
        """The prompt string of every data sample.

        Args:
            batch_data_samples: B samples, each with a string ``metainfo[prompt_key]``.

        Returns:
            B prompts.

        Raises:
            ValueError: No samples, or a sample without a string prompt.
        """
        if batch_data_samples is None:
            raise ValueError(
                f'{type(self).__name__} needs data samples carrying '
                f'metainfo[{self.prompt_key!r}]; got None'
            )
        prompts = []
        for i, sample in enumerate(batch_data_samples):
            prompt = sample.metainfo.get(self.prompt_key)
            if not isinstance(prompt, str):
                hint = (
                    'the dataset must provide the prompt and the pipeline must pack it '
                    '(Pack3DDetInputs meta_keys)'
                )
                if self.prompt_key not in sample.metainfo:  # e.g. mmdet3d's inference_detector
                    hint += f'; {INFERENCE_HINT}'
                raise ValueError(
                    f'{type(self).__name__}: data sample {i} has no string '
                    f'metainfo[{self.prompt_key!r}] (got {prompt!r}); {hint}'
                )
            prompts.append(prompt)
        return prompts

    @contextlib.contextmanager
    def text_conditioning(
        self,
        batch_data_samples: Sequence[Det3DDataSample],
        frame_index: Optional[Tensor] = None,
        inputs: Optional[dict] = None,
    ) -> Iterator[TextFeatures]:
        """Encode the samples' prompts and make the backbone hook fuse them while active.

        Args:
            batch_data_samples: Samples carrying the prompts (K of them).
            frame_index: ``(K,)`` long, which backbone output (BEV map) each prompt reads;
                None: prompt i reads map i.
            inputs: The detector's inputs (``points``, ...) of the frames, for modules that
                read the points (the heatmap prior's motion map).

        Yields:
            The prompt features (tokens ``(K, L, C_t)``).

        Raises:
            RuntimeError: Already inside a ``text_conditioning`` block.
        """
        if self._text_context is not None:
            raise RuntimeError(f'{type(self).__name__}: nested text conditioning')
        prompts = self.prompts_of(batch_data_samples)
        text = self.text_encoder(prompts)
        self._text_context = _TextContext(text, frame_index, prompts, inputs)
        try:
            yield text
        finally:
            self._text_context = None

    def _fuse_backbone_outputs(self, module: nn.Module, args: tuple, output):
        """Forward hook of the point backbone: its stages fused with the active prompts.

        Args:
            module: The backbone.
            args: Its inputs (unused).
            output: Its stages, ``(B, C_i, H_i, W_i)`` each (a tensor, list or tuple).

        Returns:
            The fused stages, ``(K, C_i, H_i, W_i)``, in the container type of ``output``.

        Raises:
            RuntimeError: The backbone ran outside ``text_conditioning``.
            ValueError: Not one BEV map per prompt.
        """
        ctx = self._text_context
        if ctx is None:
            raise RuntimeError(
                f'{type(self).__name__}: the point backbone ran without prompts; call loss(), '
                f'predict(), _forward() or predict_prompts(), or wrap the call in '
                f'`with model.text_conditioning(data_samples):`'
            )
        single = isinstance(output, Tensor)
        feats = [output] if single else list(output)
        if ctx.frame_index is not None:
            feats = [f.index_select(0, ctx.frame_index) for f in feats]
        if feats[0].shape[0] != len(ctx.text):
            raise ValueError(
                f'{type(self).__name__}: the backbone produced {feats[0].shape[0]} BEV maps '
                f'for {len(ctx.text)} prompts (a sample without any voxel at the end of the '
                f'batch makes mmdet3d count one sample less)'
            )
        fused = self.text_fusion(feats, ctx.text)
        if single:
            return fused[0]
        return type(output)(fused) if isinstance(output, tuple) else list(fused)

    def _fuse_backbone_input(self, module: nn.Module, args: tuple):
        """Forward pre-hook of the point backbone: its input BEV map fused with the prompts.

        Args:
            module: The backbone.
            args: Its positional inputs; the first is the BEV map ``(B, C, H, W)``.

        Returns:
            ``args`` with the map replaced by the fused ``(K, C, H, W)`` one.
        """
        if not args or not isinstance(args[0], Tensor):
            raise TypeError(
                f'{type(self).__name__}: fuse_at="backbone_input" needs the backbone to take the '
                f'BEV map as its first positional argument'
            )
        return (self._fuse_backbone_outputs(module, args, args[0]),) + tuple(args[1:])

    # ------------------------------------------------------------------ detector API
    def loss(self, batch_inputs_dict: dict, batch_data_samples: List[Det3DDataSample], **kwargs):
        """The stock detector's ``loss`` with the samples' prompts fused into the backbone.

        Distractors in the ground truth (:mod:`t2r_plugin.datasets.distractors`) are taken out
        before the head's loss and scored by the referent loss, if configured.
        """
        from t2r_plugin.datasets.distractors import split_distractors

        distractors, samples = [], []
        for sample in batch_data_samples:
            referents, others = split_distractors(sample.gt_instances_3d)
            if len(others):  # a shallow copy: the caller's samples keep their ground truth
                sample = copy.copy(sample)
                sample.gt_instances_3d = referents
            samples.append(sample)
            distractors.append(others)
        batch_data_samples = samples
        with self.text_conditioning(batch_data_samples, inputs=batch_inputs_dict):
            losses = super().loss(batch_inputs_dict, batch_data_samples, **kwargs)
        if self.heatmap_prior is not None:
            losses.update(self._prior_losses(batch_data_samples, distractors))
        if self.referent_loss_weight > 0:
            losses['loss_referents'] = self.referent_loss_weight * self._referent_loss(
                [s.gt_instances_3d for s in batch_data_samples], distractors
            )
        return losses

    def _referent_loss(self, referents: list, distractors: list) -> Tensor:
        """Binary cross-entropy of the kept heatmap logits at the objects' centre cells.

        Args:
            referents: Per sample the referents (``InstanceData``: ``bboxes_3d``, ``labels_3d``).
            distractors: Per sample the distractors (class labels).

        Returns:
            The mean over every object inside the head's grid (0, with a gradient, if none).
        """
        heatmaps, self._kept_heatmaps = self._kept_heatmaps, None
        if heatmaps is None:
            raise RuntimeError(f'{type(self).__name__}: the head ran no heatmaps to score')
        logits, targets = self._at_object_centres(
            heatmaps, referents, distractors, self._referent_head.train_cfg
        )
        if logits is None:
            return heatmaps.sum() * 0.0
        return nn.functional.binary_cross_entropy_with_logits(logits, targets)

    @classmethod
    def _at_object_centres(
        cls, maps: Tensor, referents: list, distractors: list, train_cfg: dict
    ) -> Tuple[Optional[Tensor], Optional[Tensor]]:
        """The values of ``maps`` at the referents' and distractors' centre cells.

        Args:
            maps: ``(K, N, H, W)``, on the head's grid.
            referents: Per sample the referents (``InstanceData``: ``bboxes_3d``, ``labels_3d``).
            distractors: Per sample the distractors.
            train_cfg: The head's ``train_cfg`` (``point_cloud_range``, ``voxel_size``,
                ``out_size_factor``): where its grid lies.

        Returns:
            ``(M,)`` values at the cell the head's targets put each object's peak in, at its
            class's channel (objects outside the grid left out), and ``(M,)`` targets: 1 for a
            referent, 0 for a distractor; ``(None, None)`` if there is no object.
        """
        _, channels, height, width = maps.shape
        values, targets = [], []
        for k, groups in enumerate(zip(referents, distractors)):
            for target, gt in zip((1.0, 0.0), groups):
                if len(gt) == 0:
                    continue
                row, col, label = cls._object_cells(gt, train_cfg, height, width, maps.device)
                inside = (label >= 0) & (label < channels)
                values.append(maps[k, label[inside], row[inside], col[inside]])
                targets.append(torch.full_like(values[-1], target))
        if not values:
            return None, None
        return torch.cat(values), torch.cat(targets)

    @staticmethod
    def _object_cells(
        gt, train_cfg: dict, height: int, width: int, device: torch.device
    ) -> Tuple[Tensor, Tensor, Tensor]:
        """Rows, columns and labels ``(M,)`` of the objects' centre cells inside the grid.

        The cell the head's targets put an object's peak in (``CenterHead.get_targets``: the
        floor of its centre over the cell size); objects outside the grid are left out.
        """
        x0, y0 = float(train_cfg['point_cloud_range'][0]), float(train_cfg['point_cloud_range'][1])
        cell_x = float(train_cfg['voxel_size'][0]) * train_cfg['out_size_factor']
        cell_y = float(train_cfg['voxel_size'][1]) * train_cfg['out_size_factor']
        centre = gt.bboxes_3d.gravity_center.to(device)
        col = ((centre[:, 0] - x0) / cell_x).floor().long()
        row = ((centre[:, 1] - y0) / cell_y).floor().long()
        label = gt.labels_3d.to(device).long()
        inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        return row[inside], col[inside], label[inside]

    def _observe_motion(self, referents: list, distractors: list) -> None:
        """Hand the heatmap prior the batch's motion channels at its objects' centre cells.

        The referents' and the distractors' cells of each sample, to the prior's
        ``motion_discriminant`` statistics (with the sample's prompt's word ids) and to its
        ``motion_replay`` (with the word ids, the prompt vector and the objects' classes; with
        its ``place``, each cell's position encoding after its motion channels).
        """
        observation, self._prior_motion_observation = self._prior_motion_observation, None
        if observation is None:
            raise RuntimeError(f'{type(self).__name__}: the heatmap prior ran no motion map')
        motion, word_ids, prompts = observation
        _, _, height, width = motion.shape
        prior = self.heatmap_prior
        place = None  # the position encoding, read at the objects' cells only
        if prior.motion_replay is not None and prior.replay_place:
            place = prior.position_encoding(height, width, motion.device).to(motion.dtype)
        train_cfg = self._prior_head.train_cfg
        cells, placed, labels = [], [], []
        for group in (referents, distractors):
            per_sample, per_placed, per_label = [], [], []
            for k, gt in enumerate(group):
                row, col, label = self._object_cells(gt, train_cfg, height, width, motion.device)
                at = motion[k][:, row, col].T  # (n, M)
                per_sample.append(at)
                per_placed.append(at if place is None else torch.cat([at, place[:, row, col].T], 1))
                per_label.append(label)
            cells.append(per_sample)
            placed.append(per_placed)
            labels.append(per_label)
        if prior.motion_discriminant is not None:
            prior.motion_discriminant.observe(word_ids, *cells)
        if prior.motion_replay is not None:
            prior.motion_replay.add(word_ids, prompts, *placed, *labels)

    def _prior_losses(
        self, batch_data_samples: List[Det3DDataSample], distractors: Optional[list] = None
    ) -> dict:
        """The prior's own losses and the head's before the prior, against the referents.

        The head's target heatmaps (``get_targets``: a Gaussian per referent) and its heatmap
        loss (``loss_cls``) score, per task, ``σ(bias + init_logit)`` weighted by
        ``heatmap_prior.loss_weight`` (``loss_heatmap_prior``: the prior learns where the
        prompt's referents are, a direct signal beside the one it gets through the summed
        heatmap) and the head's heatmap before the prior weighted by
        ``heatmap_prior.base_loss_weight`` (``loss_heatmap_base``: the head stays a detector of
        the referents on its own, as the text fusion alone trains it); probabilities clipped
        to [1e-4, 1 - 1e-4]. With ``suppress='gate'`` and ``gate_loss_weight``
        (``loss_prior_gate``): the binary cross-entropy of the gate ``σ(z)`` (its output is
        ``log σ(z)``; computed from the logits ``z``) at the referents' centre cells (1) and
        the distractors' (0), and with ``gate_negative_score`` at the head's own answers that
        no referent explains (0, :meth:`_gate_hard_negatives`); with ``gate_answer_weight``
        (``loss_prior_gate_answers``) at every cell, weighted by the head's probability
        (:meth:`_gate_answer_loss`); with ``rank_loss_weight`` (``loss_prior_rank``) a
        pairwise ranking loss of the prior's output at the referents over the distractors
        (:meth:`_rank_loss`). No weight set: no loss.

        Args:
            batch_data_samples: The samples, their ground truth the referents only.
            distractors: Per sample the distractors taken out of it (None: none).
        """
        prior = self.heatmap_prior
        biases, self._prior_biases = self._prior_biases, None
        bases, self._prior_bases = self._prior_bases, None
        gate, self._prior_gate_logits = self._prior_gate_logits, None
        gts = [s.gt_instances_3d for s in batch_data_samples]
        if getattr(prior, 'observes_motion', False):
            self._observe_motion(
                gts, distractors if distractors is not None else [gt[:0] for gt in gts]
            )
        weights = dict(prior=prior.loss_weight, base=getattr(prior, 'base_loss_weight', 0.0))
        gate_weight = getattr(prior, 'gate_loss_weight', 0.0)
        rank_weight = getattr(prior, 'rank_loss_weight', 0.0)
        losses = {}
        if getattr(prior, 'motion_replay', None) is not None:
            replay = prior.motion_replay_loss()
            if replay is not None:
                losses['loss_prior_motion_replay'] = replay
        if not any(w > 0 for w in (*weights.values(), gate_weight, rank_weight)):
            return losses
        if biases is None:
            raise RuntimeError(f'{type(self).__name__}: the head ran no heatmap prior')
        head = self._prior_head
        if rank_weight > 0:
            losses['loss_prior_rank'] = rank_weight * self._rank_loss(
                torch.cat(biases[0], 1),
                gts,
                distractors if distractors is not None else [gt[:0] for gt in gts],
                head.train_cfg,
            )
        negative_score = getattr(prior, 'gate_negative_score', None) if gate_weight > 0 else None
        answer_weight = getattr(prior, 'gate_answer_weight', 0.0)
        heatmaps = None  # the head's targets, per task (K, N_task, H, W)
        if negative_score is not None or answer_weight > 0 or any(w > 0 for w in weights.values()):
            pad = getattr(head, '_with_zero_velocity', None)  # 7-d VoD boxes -> CenterHead's 9-d
            heatmaps = head.get_targets([pad(gt) for gt in gts] if pad is not None else gts)[0]
        if gate_weight > 0:
            if gate is None:
                raise RuntimeError(f'{type(self).__name__}: the heatmap prior ran no gate')
            if distractors is None:
                distractors = [gt[:0] for gt in gts]
            logits, targets = self._at_object_centres(gate, gts, distractors, head.train_cfg)
            if negative_score is not None or answer_weight > 0:  # all tasks' channels at once
                base_all, targets_all = torch.cat(bases, 1), torch.cat(heatmaps, 1)
            if negative_score is not None:
                hard = self._gate_hard_negatives(
                    gate, base_all, targets_all, negative_score, prior.gate_negatives
                )
                if logits is None:
                    logits, targets = hard, torch.zeros_like(hard)
                else:
                    logits = torch.cat([logits, hard])
                    targets = torch.cat([targets, torch.zeros_like(hard)])
            if logits is None or not len(logits):
                loss = gate.sum() * 0.0
            else:
                loss = nn.functional.binary_cross_entropy_with_logits(logits, targets)
            losses['loss_prior_gate'] = gate_weight * loss
            if answer_weight > 0:
                losses['loss_prior_gate_answers'] = answer_weight * self._gate_answer_loss(
                    gate, base_all, targets_all
                )
        if not any(w > 0 for w in weights.values()):
            return losses
        for task, target in enumerate(heatmaps):
            avg = max(target.eq(1).float().sum().item(), 1)
            # as mmdet3d's clip_sigmoid (without its in-place sigmoid: the logits are views);
            # the prior's own from the head's initial logit (-2.19: probability 0.1), not 0,
            # where the zero bias starts: 0.5 on every background cell made the first losses
            # ~1,000 per task
            logits = dict(prior=biases[0][task] + prior.init_logit, base=bases[task])
            for key, weight in weights.items():
                if weight > 0:
                    pred = logits[key].sigmoid().clamp(1e-4, 1 - 1e-4)
                    losses[f'task{task}.loss_heatmap_{key}'] = weight * head.loss_cls(
                        pred, target, avg_factor=avg
                    )
        return losses

    @classmethod
    def _rank_loss(
        cls, maps: Tensor, referents: list, distractors: list, train_cfg: dict
    ) -> Tensor:
        """Pairwise logistic ranking loss of ``maps`` at the referents over the distractors.

        Args:
            maps: ``(K, N, H, W)`` the prior's output, all tasks' channels.
            referents: Per sample the referents (``InstanceData``).
            distractors: Per sample the distractors.
            train_cfg: The head's ``train_cfg`` (where its grid lies).

        Returns:
            The mean over the samples with both of the mean over their (referent ``r``,
            distractor ``d``) pairs of ``softplus(m_d - m_r)``, ``m`` the map at the object's
            centre cell and class channel (:meth:`_at_object_centres`); 0 with a gradient
            where no sample has a pair.
        """
        per_sample = []
        for k in range(maps.shape[0]):
            values, targets = cls._at_object_centres(
                maps[k : k + 1], referents[k : k + 1], distractors[k : k + 1], train_cfg
            )
            if values is None:
                continue
            pos, neg = values[targets > 0.5], values[targets < 0.5]
            if len(pos) and len(neg):
                per_sample.append(nn.functional.softplus(neg[None, :] - pos[:, None]).mean())
        if not per_sample:
            return maps.sum() * 0.0
        return torch.stack(per_sample).mean()

    @staticmethod
    def _gate_answer_loss(gate: Tensor, base: Tensor, targets: Tensor) -> Tensor:
        """The gate's cross-entropy against the referents' heatmaps where the head answers.

        Args:
            gate: ``(K, N, H, W)`` gate logits.
            base: ``(K, N, H, W)`` the head's heatmap logits before the prior.
            targets: ``(K, N, H, W)`` the head's target heatmaps of the referents (a Gaussian
                each, in [0, 1]).

        Returns:
            The mean over cells and channels of ``BCE(σ(gate), targets)`` weighted by the
            head's probability ``σ(base)`` (detached): the gate learns most where the head's
            answer is, referent or not.
        """
        weight = base.detach().sigmoid()
        bce = nn.functional.binary_cross_entropy_with_logits(
            gate, targets.to(gate.dtype), reduction='none'
        )
        return (weight * bce).sum() / weight.sum().clamp(min=1e-6)

    @staticmethod
    def _gate_hard_negatives(
        gate: Tensor, base: Tensor, targets: Tensor, min_score: float, per_sample: int
    ) -> Tensor:
        """The gate's logits where the head would answer and no referent is.

        Args:
            gate: ``(K, N, H, W)`` gate logits.
            base: ``(K, N, H, W)`` the head's heatmap logits before the prior.
            targets: ``(K, N, H, W)`` the head's target heatmaps of the referents (a Gaussian
                each).
            min_score: Least probability of the head's peak.
            per_sample: At most this many, the strongest, per sample.

        Returns:
            ``(M,)`` the gate's logits at the local maxima (3 x 3) of the head's probability
            that reach ``min_score`` outside every referent's Gaussian: the answers the prompt
            leaves out (other classes, unnamed objects, the head's false positives).
        """
        prob = base.detach().sigmoid()
        peak = prob == nn.functional.max_pool2d(prob, 3, stride=1, padding=1)
        candidate = peak & (prob >= min_score) & (targets <= 0)
        score = prob.masked_fill(~candidate, 0.0).flatten(1)
        top, index = score.topk(min(per_sample, score.shape[1]), dim=1)
        return gate.flatten(1).gather(1, index)[top > 0]

    def predict(self, batch_inputs_dict: dict, batch_data_samples: List[Det3DDataSample], **kwargs):
        """The stock detector's ``predict`` with the samples' prompts fused into the backbone."""
        with self.text_conditioning(batch_data_samples, inputs=batch_inputs_dict):
            return super().predict(batch_inputs_dict, batch_data_samples, **kwargs)

    def _forward(
        self,
        batch_inputs_dict: dict,
        batch_data_samples: Optional[List[Det3DDataSample]] = None,
        **kwargs,
    ):
        """The stock detector's tensor mode with the samples' prompts fused in."""
        # Tensor mode as the stock detector has it (mmdet3d's MVX detectors have none).
        with self.text_conditioning(batch_data_samples, inputs=batch_inputs_dict):
            return super()._forward(batch_inputs_dict, batch_data_samples, **kwargs)

    @torch.no_grad()
    def predict_prompts(
        self, data: dict, prompts: Sequence[str], prompt_ids: Optional[Sequence[str]] = None
    ) -> List[Det3DDataSample]:
        """Detect the objects of K prompts in one frame, running the point branch once.

        Args:
            data: One frame as the data loader gives it (``inputs=dict(points=[(N, F)])``,
                ``data_samples=[Det3DDataSample]``), i.e. before the data preprocessor.
            prompts: K prompt strings.
            prompt_ids: Optional K ids stored as ``metainfo['prompt_id']``.

        Returns:
            K data samples (copies of the frame's sample with ``prompt`` set), each with its
            ``pred_instances_3d``; equal to K single-prompt ``test_step`` runs.
        """
        prompts = list(prompts)
        if not prompts:
            raise ValueError('predict_prompts needs at least one prompt')
        if prompt_ids is not None and len(prompt_ids) != len(prompts):
            raise ValueError(
                f'predict_prompts: {len(prompt_ids)} prompt ids for {len(prompts)} prompts'
            )
        data = self.data_preprocessor(data, False)
        inputs, samples = data['inputs'], data['data_samples']
        if len(samples) != 1:
            raise ValueError(f'predict_prompts takes one frame, got {len(samples)} samples')
        per_prompt = []
        for i, prompt in enumerate(prompts):
            sample = samples[0].clone()
            meta = {self.prompt_key: prompt}
            if prompt_ids is not None:
                meta['prompt_id'] = prompt_ids[i]
            sample.set_metainfo(meta)
            per_prompt.append(sample)
        frame_index = torch.zeros(
            len(prompts), dtype=torch.long, device=next(self.parameters()).device
        )
        with self.text_conditioning(per_prompt, frame_index, inputs):
            return super().predict(inputs, per_prompt)


_CLASSES: Dict[type, type] = {}


def text_conditioned_class(base: type) -> type:
    """The text-conditioned subclass of a detector class.

    Created once per class, with the module-level name ``TextConditioned<Base>`` so that
    models pickle.

    Args:
        base: A registered mmdet3d detector class, e.g. ``CenterPoint``.

    Returns:
        The subclass of ``TextConditionedMixin`` and ``base``.

    Raises:
        TypeError: ``base`` is not a ``Base3DDetector`` subclass.
    """
    if not (isinstance(base, type) and issubclass(base, Base3DDetector)):
        raise TypeError(f'text conditioning needs an mmdet3d Base3DDetector class, got {base!r}')
    cls = _CLASSES.get(base)
    if cls is None:
        name = f'TextConditioned{base.__name__}'
        cls = type(
            name,
            (TextConditionedMixin, base),
            {
                '__module__': __name__,
                '__qualname__': name,
                '__doc__': f'{base.__name__} conditioned on prompts (see TextConditionedMixin).',
            },
        )
        _CLASSES[base] = cls
        globals()[name] = cls
    return cls


@MODELS.register_module(name='TextConditioned3DDetector')
def build_text_conditioned_detector(
    detector_type: str,
    text_encoder: dict,
    fusion: dict,
    prompt_key: str = 'prompt',
    fuse_at: str = 'backbone_outputs',
    heatmap_prior: Optional[dict] = None,
    referent_loss: Optional[dict] = None,
    **detector_cfg,
) -> nn.Module:
    """Build a text-conditioned version of a registered mmdet3d detector.

    Args:
        detector_type: Registered detector class, e.g. ``'VoxelNet'`` or ``'CenterPoint'``.
        text_encoder: Prompt encoder config.
        fusion: Backbone-output fusion config (see `TextConditionedMixin`).
        prompt_key: Metainfo key of the prompt.
        fuse_at: ``'backbone_outputs'`` or ``'backbone_input'`` (see `TextConditionedMixin`).
        heatmap_prior: Optional prompt prior on the head's heatmaps (see
            `TextConditionedMixin`).
        referent_loss: Optional ``dict(loss_weight=w)``: referents against distractors on
            the heatmaps (see `TextConditionedMixin`).
        **detector_cfg: Everything the stock detector takes (its config minus ``type``).

    Returns:
        An instance of ``TextConditioned<detector_type>``, a subclass of the stock class.
    """
    base = MODELS.get(detector_type)
    if base is None:
        raise KeyError(
            f'TextConditioned3DDetector: detector_type {detector_type!r} is not a '
            f'registered mmdet3d model'
        )
    cls = text_conditioned_class(base)
    return cls(
        text_encoder=text_encoder,
        fusion=fusion,
        prompt_key=prompt_key,
        fuse_at=fuse_at,
        heatmap_prior=heatmap_prior,
        referent_loss=referent_loss,
        **detector_cfg,
    )
