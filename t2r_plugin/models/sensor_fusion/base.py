"""What every sensor-fusion module shares: per-sensor BEV maps in, one BEV map out.

A sensor-fusion module merges the BEV maps of several sensors' branches (e.g. 4D radar and
LiDAR pillars scattered to one grid) into the one map the shared backbone reads. It takes

* ``feats``: a dict ``{sensor: (B, C_s, H, W)}`` (any order; the module's ``sensors`` fix
  it) or a list / tuple in the order of ``sensors``;
* ``valid``: an optional ``(B, S)`` bool mask, True where sample ``b`` has sensor ``s``
  (absent, dropped, or without a point in range: False); None means every sensor is present;
* ``text``: the prompt features (:class:`~t2r_plugin.models.text_encoders.TextFeatures`, one
  prompt per map), used by the modules whose ``uses_text`` is True and ignored otherwise;

and returns ``(B, out_channels, H, W)``. A missing sensor contributes nothing: its map is
never read for that sample (the modules zero it or give it weight 0), so the output does not
depend on whatever the branch produced there. :class:`BaseSensorFusion` gives the interface and
its checks; a new module subclasses it, registers in mmdet3d's ``MODELS`` and implements
``fuse``.
"""

from __future__ import annotations

from typing import List, Mapping, Optional, Sequence, Tuple, Union

import torch
from mmengine.model import BaseModule
from torch import Tensor

from ..text_encoders import TextFeatures

#: Per-sensor BEV maps: by name, or in the module's sensor order.
SensorFeats = Union[Mapping[str, Tensor], Sequence[Tensor]]

__all__ = ['BaseSensorFusion', 'SensorFeats']


class BaseSensorFusion(BaseModule):
    """Interface and input checks of the sensor-fusion modules (see the module docstring).

    Args:
        sensors: Sensor names, in the order the module stacks them (>= 1, distinct).
        in_channels: ``C_s`` of each sensor's BEV map (one int for all, or one per sensor).
        out_channels: ``C`` of the fused map.
        init_cfg: mmengine initialisation config.
    """

    #: Whether ``forward`` needs the prompt features.
    uses_text = False

    def __init__(
        self,
        sensors: Sequence[str],
        in_channels: Union[int, Sequence[int]],
        out_channels: int,
        init_cfg: Optional[dict] = None,
    ) -> None:
        super().__init__(init_cfg=init_cfg)
        sensors = [str(s) for s in sensors]
        if not sensors or len(set(sensors)) != len(sensors):
            raise ValueError(
                f'{type(self).__name__}: sensors must be distinct names, got {sensors}'
            )
        if isinstance(in_channels, int):
            in_channels = [in_channels] * len(sensors)
        in_channels = [int(c) for c in in_channels]
        if len(in_channels) != len(sensors):
            raise ValueError(
                f'{type(self).__name__}: {len(in_channels)} in_channels for {len(sensors)} '
                f'sensors {sensors}'
            )
        self.sensors = sensors
        self.in_channels = in_channels
        self.out_channels = int(out_channels)

    def stack_inputs(
        self, feats: SensorFeats, valid: Optional[Tensor] = None
    ) -> Tuple[List[Tensor], Tensor]:
        """Check the inputs and put them in the module's sensor order.

        Args:
            feats: Per-sensor maps ``(B, C_s, H, W)`` (dict by name, or list in order).
            valid: ``(B, S)`` bool, or None (all present).

        Returns:
            The S maps in ``sensors`` order and the ``(B, S)`` bool mask.

        Raises:
            ValueError: Sensors missing or unknown, wrong shapes or channels, a bad mask.
        """
        name = type(self).__name__
        if isinstance(feats, Mapping):
            if set(feats) != set(self.sensors):
                raise ValueError(
                    f'{name}: expected the BEV maps of sensors {self.sensors}, got {list(feats)}'
                )
            maps = [feats[s] for s in self.sensors]
        else:
            maps = list(feats)
            if len(maps) != len(self.sensors):
                raise ValueError(
                    f'{name}: {len(maps)} BEV maps for the {len(self.sensors)} sensors '
                    f'{self.sensors}'
                )
        ref = maps[0]
        for sensor, x, channels in zip(self.sensors, maps, self.in_channels):
            if x.dim() != 4 or x.shape[1] != channels:
                raise ValueError(
                    f'{name}: sensor {sensor!r} needs a BEV map (B, {channels}, H, W), got '
                    f'{tuple(x.shape)}'
                )
            if x.shape[0] != ref.shape[0] or x.shape[2:] != ref.shape[2:]:
                raise ValueError(
                    f'{name}: the sensors need one BEV grid and batch; {self.sensors[0]!r} has '
                    f'{tuple(ref.shape)}, {sensor!r} {tuple(x.shape)}'
                )
        batch = ref.shape[0]
        if valid is None:
            valid = torch.ones(batch, len(maps), dtype=torch.bool, device=ref.device)
        elif valid.shape != (batch, len(maps)) or valid.dtype != torch.bool:
            raise ValueError(
                f'{name}: valid must be a ({batch}, {len(maps)}) bool mask, got '
                f'{tuple(valid.shape)} {valid.dtype}'
            )
        return maps, valid.to(ref.device)

    def forward(
        self,
        feats: SensorFeats,
        valid: Optional[Tensor] = None,
        text: Optional[TextFeatures] = None,
    ) -> Tensor:
        """Fuse the sensors' BEV maps.

        Args:
            feats: Per-sensor maps ``(B, C_s, H, W)``.
            valid: ``(B, S)`` bool mask of the present sensors, or None (all present).
            text: Prompt features of the B samples (required when ``uses_text``).

        Returns:
            ``(B, out_channels, H, W)``.
        """
        maps, valid = self.stack_inputs(feats, valid)
        if self.uses_text:
            if text is None:
                raise ValueError(f'{type(self).__name__} needs the prompt features (text=...)')
            if len(text) != maps[0].shape[0]:
                raise ValueError(
                    f'{type(self).__name__}: {len(text)} prompts for {maps[0].shape[0]} BEV maps'
                )
        return self.fuse(maps, valid, text)

    def fuse(self, maps: List[Tensor], valid: Tensor, text: Optional[TextFeatures]) -> Tensor:
        """The module's fusion of checked inputs (see ``forward``)."""
        raise NotImplementedError

    @staticmethod
    def zero_missing(maps: List[Tensor], valid: Tensor) -> List[Tensor]:
        """Each map with the samples that lack its sensor set to exactly 0 (NaN included)."""
        return [
            torch.where(valid[:, s, None, None, None], x, torch.zeros_like(x))
            for s, x in enumerate(maps)
        ]
