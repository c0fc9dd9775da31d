"""Prompt-aware augmentation: flips, rotations and scalings that keep the prompt true.

Geometry that a prompt describes must stay true after augmentation:

- :class:`PromptAwareRandomFlip3D`: a BEV horizontal flip (y -> -y) swaps left and right, so
  the prompt's side words are swapped with it (:func:`~.prompt_tags.swap_sides`); a prompt with an
  ambiguous "left"/"right" is not flipped.
- :class:`PromptAwareGlobalRotScaleTrans`: rotation, scaling and translation are each frozen
  (set to identity) for prompts that they would falsify, by default

  =========================================  ==================================================
  the prompt constrains                      frozen
  =========================================  ==================================================
  position (left / right / ahead / lane)     rotation, translation
  depth (metres, depth words)                rotation, translation; scaling only when the
                                             metre numbers can be rewritten
                                             (:func:`~.prompt_tags.rescale_lengths`), else frozen
  velocity (speed numbers, speed words)      scaling, translation
  motion (approaching, crossing, ...)        translation; rotation too for "crossing"
  =========================================  ==================================================

  Radial velocities are invariant to rotations and flips about the sensor, so motion words
  such as "approaching" survive both; a rotation turns a "crossing" object into an
  approaching one relative to the road, so "crossing" freezes rotation.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from mmdet3d.datasets.transforms import GlobalRotScaleTrans, RandomFlip3D
from mmdet3d.registry import TRANSFORMS

from t2r_plugin.datasets.prompt_tags import prompt_constraints, rescale_lengths, swap_sides
from t2r_plugin.errors import InvalidInputError


@TRANSFORMS.register_module()
class PromptAwareRandomFlip3D(RandomFlip3D):
    """BEV horizontal flip that keeps the prompt true.

    When a flip is drawn, the prompt's side words are swapped; a prompt with an ambiguous
    left/right word is left unflipped (``prompt_flip_skipped=True``). Vertical (x) flips would
    put objects behind a forward-looking radar and are refused.

    Required keys: ``points``, ``gt_bboxes_3d`` (optional), ``prompt``. Modified: those and
    ``prompt``. Added: ``pcd_horizontal_flip``, ``pcd_vertical_flip``, ``prompt_flip_skipped``.

    Args:
        flip_ratio_bev_horizontal: Probability of a horizontal flip.
        **kwargs: Passed to :class:`~mmdet3d.datasets.transforms.RandomFlip3D`.
    """

    def __init__(self, flip_ratio_bev_horizontal: float = 0.5, **kwargs) -> None:
        if kwargs.get('flip_ratio_bev_vertical', 0.0):
            raise ValueError(
                'PromptAwareRandomFlip3D does not flip vertically (x -> -x would '
                'put objects behind a forward-looking radar)'
            )
        kwargs.setdefault('sync_2d', False)
        super().__init__(flip_ratio_bev_horizontal=flip_ratio_bev_horizontal, **kwargs)

    def transform(self, input_dict: dict) -> dict:
        """Flip points and boxes, and the prompt's side words with them (or skip the flip)."""
        if 'img' in input_dict:
            raise InvalidInputError('PromptAwareRandomFlip3D handles point clouds only')
        flip = input_dict.get('pcd_horizontal_flip')
        if flip is None:
            flip = bool(np.random.rand() < self.flip_ratio_bev_horizontal)
        skipped = False
        if flip and 'prompt' in input_dict:
            rewritten, ok = swap_sides(input_dict['prompt'])
            if ok:
                input_dict['prompt'] = rewritten
            else:
                flip, skipped = False, True
        input_dict['pcd_horizontal_flip'] = flip
        input_dict['pcd_vertical_flip'] = False
        input_dict['prompt_flip_skipped'] = skipped
        return super().transform(input_dict)


#: Default augmentations frozen per constraint ('rot', 'scale', 'trans').
DEFAULT_FROZEN: Dict[str, Tuple[str, ...]] = {
    'position': ('rot', 'trans'),
    'depth': ('rot', 'trans'),
    'velocity': ('scale', 'trans'),
    'motion': ('trans',),
    'crossing': ('rot',),
}


@TRANSFORMS.register_module()
class PromptAwareGlobalRotScaleTrans(GlobalRotScaleTrans):
    """Global rotation / scaling / translation that never falsifies the prompt.

    Which augmentations a prompt freezes is given by ``frozen`` (default: the table in the
    module docstring). For a depth prompt, scaling is applied only if ``rewrite_depth`` is set
    and every metre number can be multiplied by the scale factor; the rewritten prompt then
    replaces ``prompt``. Samples without a ``prompt`` key are augmented freely.

    Added keys (as in mmdet3d): ``pcd_rotation``, ``pcd_rotation_angle``,
    ``pcd_scale_factor``, ``pcd_trans``; plus ``prompt_frozen_aug`` (the frozen operations).

    Args:
        rot_range: Rotation range (rad) about z.
        scale_ratio_range: Scale range.
        translation_std: Translation std (m) per axis.
        rewrite_depth: Rewrite metre numbers when scaling a depth prompt.
        frozen: Override of :data:`DEFAULT_FROZEN`.
        shift_height: As in mmdet3d.
    """

    def __init__(
        self,
        rot_range: Union[float, List[float]] = [-0.78539816, 0.78539816],
        scale_ratio_range: List[float] = [0.95, 1.05],
        translation_std: Union[float, List[float]] = [0, 0, 0],
        rewrite_depth: bool = True,
        frozen: Optional[Dict[str, Sequence[str]]] = None,
        shift_height: bool = False,
    ) -> None:
        super().__init__(
            rot_range=rot_range,
            scale_ratio_range=scale_ratio_range,
            translation_std=translation_std,
            shift_height=shift_height,
        )
        self.rewrite_depth = rewrite_depth
        self.frozen = {k: tuple(v) for k, v in (frozen or DEFAULT_FROZEN).items()}
        bad = {op for ops in self.frozen.values() for op in ops} - {'rot', 'scale', 'trans'}
        if bad:
            raise ValueError(f'frozen operations must be rot / scale / trans, got {sorted(bad)}')

    def frozen_ops(self, prompt: Optional[str]) -> set:
        """The operations the prompt forbids (before any depth rewriting)."""
        if prompt is None:
            return set()
        cons = prompt_constraints(prompt)
        ops = set()
        for name in ('position', 'depth', 'velocity', 'motion', 'crossing'):
            if getattr(cons, name):
                ops.update(self.frozen.get(name, ()))
        if cons.depth and not self.rewrite_depth:
            ops.add('scale')
        return ops

    def transform(self, input_dict: dict) -> dict:
        """Rotate / scale / translate, keeping identity what the prompt describes."""
        prompt = input_dict.get('prompt')
        frozen = self.frozen_ops(prompt)
        input_dict.setdefault('transformation_3d_flow', [])

        angle = 0.0 if 'rot' in frozen else float(np.random.uniform(*self.rot_range))
        boxes = input_dict.get('gt_bboxes_3d')
        if boxes is not None and len(boxes.tensor) != 0:
            input_dict['points'], rot_mat_t = boxes.rotate(angle, input_dict['points'])
        else:
            rot_mat_t = input_dict['points'].rotate(angle)
        input_dict['pcd_rotation'] = rot_mat_t
        input_dict['pcd_rotation_angle'] = angle

        if 'scale' in frozen:
            scale = 1.0
        else:
            scale = float(
                input_dict.get('pcd_scale_factor', np.random.uniform(*self.scale_ratio_range))
            )
            if prompt is not None and prompt_constraints(prompt).depth and scale != 1.0:
                rewritten = rescale_lengths(prompt, scale)
                if rewritten is None:
                    scale = 1.0
                    frozen.add('scale')
                else:
                    input_dict['prompt'] = rewritten
        input_dict['pcd_scale_factor'] = scale
        self._scale_bbox_points(input_dict)

        if 'trans' in frozen:
            trans = np.zeros(3, dtype=np.float32)
        else:
            trans = np.random.normal(
                scale=np.array(self.translation_std, dtype=np.float32), size=3
            ).astype(np.float32)
        input_dict['points'].translate(trans)
        if boxes is not None:
            boxes.translate(trans)
        input_dict['pcd_trans'] = trans
        input_dict['prompt_frozen_aug'] = sorted(frozen)
        input_dict['transformation_3d_flow'].extend(['R', 'S', 'T'])
        return input_dict

    def __repr__(self) -> str:
        return (
            f'{self.__class__.__name__}(rot_range={self.rot_range}, '
            f'scale_ratio_range={self.scale_ratio_range}, '
            f'translation_std={self.translation_std}, rewrite_depth={self.rewrite_depth})'
        )
