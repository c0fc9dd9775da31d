"""DCNv3-style deformable convolution in pure PyTorch (runs on CPU and CUDA).

The paper's Deformable FPN (eq. for ``y(r0)``) follows InternImage's DCNv3:

    y(r0) = sum_g sum_k w_g * m_g^k * x_g(r0 + r_k + dr_g^k)

``G`` groups split the channels; each group has its own offsets ``dr_g^k``
and modulation scalars ``m_g^k`` for the ``K`` kernel points, and the
projection weight ``w_g`` is shared by all kernel points of the group (this
is what separates DCNv3 from DCNv2, whose weight differs per kernel point).
Because ``w_g`` does not depend on ``k``, the sum over ``k`` can be done first
(:func:`dcnv3_core`) and ``w_g`` applied afterwards as a 1x1 projection: K
times fewer multiply-adds than an im2col deformable convolution.

Tensor conventions (the same as mmcv's ``ModulatedDeformConv2d``, so both can
be checked against each other):

* ``offset``: ``(B, G * K * 2, Ho, Wo)``, channel ``(g * K + k) * 2`` holds the
  row (``dy``) and ``+ 1`` the column (``dx``) offset in input pixels; kernel
  points ``k`` run row-major over the ``kh x kw`` window.
* ``mask``: ``(B, G * K, Ho, Wo)``, channel ``g * K + k``.
* Samples outside the input read zeros (bilinear weights of outside corners
  are dropped), exactly like mmcv's kernels.

Bilinear sampling goes through :func:`torch.nn.functional.grid_sample`, a
fused native kernel with its own backward on CPU and CUDA, instead of four
explicit gathers. mmcv's compiled ``modulated_deform_conv2d`` computes the same
core and can be selected with ``impl='mmcv'``.
"""
from typing import Optional, Sequence, Tuple, Union

import torch
import torch.nn.functional as F
from mmengine.model import BaseModule
from torch import Tensor, nn

from mmdet3d.registry import MODELS

IntPair = Union[int, Sequence[int]]

__all__ = [
    'dcnv3_core', 'dcnv3_core_mmcv', 'modulated_deform_conv2d_pytorch',
    'deform_sample', 'DCNv3', 'DCNv3Block', 'mmcv_dcn_available'
]


def _pair(value: IntPair, name: str) -> Tuple[int, int]:
    if isinstance(value, int):
        return value, value
    value = tuple(int(v) for v in value)
    if len(value) != 2:
        raise ValueError(f'{name} must be an int or a pair, got {value}')
    return value


def _out_size(size: int, kernel: int, stride: int, padding: int,
              dilation: int) -> int:
    return (size + 2 * padding - dilation * (kernel - 1) - 1) // stride + 1


def _check_inputs(x: Tensor, offset: Tensor, mask: Optional[Tensor],
                  kernel_size: Tuple[int, int], stride: Tuple[int, int],
                  padding: Tuple[int, int], dilation: Tuple[int, int],
                  groups: int) -> Tuple[int, int]:
    """Validate shapes; return the output size ``(Ho, Wo)``."""
    if x.dim() != 4:
        raise ValueError(f'deformable conv: input must be B x C x H x W, '
                         f'got shape {tuple(x.shape)}')
    b, c, h, w = x.shape
    if groups < 1 or c % groups:
        raise ValueError(f'deformable conv: {c} input channels cannot be '
                         f'split into {groups} groups')
    ho = _out_size(h, kernel_size[0], stride[0], padding[0], dilation[0])
    wo = _out_size(w, kernel_size[1], stride[1], padding[1], dilation[1])
    if ho < 1 or wo < 1:
        raise ValueError(f'deformable conv: input {h}x{w} is too small for '
                         f'kernel {kernel_size}, padding {padding}, '
                         f'dilation {dilation}')
    k = kernel_size[0] * kernel_size[1]
    want_offset = (b, groups * k * 2, ho, wo)
    want_mask = (b, groups * k, ho, wo)
    if tuple(offset.shape) != want_offset:
        raise ValueError(f'deformable conv: offset must have shape '
                         f'{want_offset} (B, groups*K*2, Ho, Wo), '
                         f'got {tuple(offset.shape)}')
    if mask is not None and tuple(mask.shape) != want_mask:
        raise ValueError(f'deformable conv: mask must have shape {want_mask} '
                         f'(B, groups*K, Ho, Wo), got {tuple(mask.shape)}')
    return ho, wo


def _reference_grid(h: int, w: int, ho: int, wo: int,
                    kernel_size: Tuple[int, int], stride: Tuple[int, int],
                    padding: Tuple[int, int], dilation: Tuple[int, int],
                    dtype: torch.dtype,
                    device: torch.device) -> Tuple[Tensor, Tensor]:
    """Normalized sampling grid of the regular kernel, ``(K, Ho, Wo)`` each.

    Coordinates follow ``grid_sample(align_corners=False)``: pixel ``p`` of a
    size-``n`` axis sits at ``(2 * p + 1) / n - 1``.
    """
    kh, kw = kernel_size
    rows = (torch.arange(ho, device=device, dtype=torch.float64) * stride[0] -
            padding[0])
    cols = (torch.arange(wo, device=device, dtype=torch.float64) * stride[1] -
            padding[1])
    krows = torch.arange(kh, device=device, dtype=torch.float64) * dilation[0]
    kcols = torch.arange(kw, device=device, dtype=torch.float64) * dilation[1]
    # (kh, kw, Ho, Wo) -> (K, Ho, Wo), kernel points row-major.
    py = (krows.view(kh, 1, 1, 1) + rows.view(1, 1, ho, 1)).expand(
        kh, kw, ho, wo).reshape(kh * kw, ho, wo)
    px = (kcols.view(1, kw, 1, 1) + cols.view(1, 1, 1, wo)).expand(
        kh, kw, ho, wo).reshape(kh * kw, ho, wo)
    gy = (2 * py + 1) / h - 1
    gx = (2 * px + 1) / w - 1
    return gy.to(dtype), gx.to(dtype)


def deform_sample(x: Tensor,
                  offset: Tensor,
                  kernel_size: IntPair,
                  stride: IntPair = 1,
                  padding: IntPair = 0,
                  dilation: IntPair = 1,
                  groups: int = 1) -> Tensor:
    """Bilinearly sample every kernel point at its deformed position.

    Args:
        x (Tensor): Input, ``(B, C, H, W)``.
        offset (Tensor): ``(B, G*K*2, Ho, Wo)`` offsets in pixels (layout in
            the module docstring).
        kernel_size, stride, padding, dilation: Of the regular kernel.
        groups (int): ``G``, the number of offset groups; ``C % G == 0``.

    Returns:
        Tensor: ``(B * G, C // G, K, Ho * Wo)`` samples, zeros outside.
    """
    kernel_size = _pair(kernel_size, 'kernel_size')
    stride = _pair(stride, 'stride')
    padding = _pair(padding, 'padding')
    dilation = _pair(dilation, 'dilation')
    b, c, h, w = x.shape
    k = kernel_size[0] * kernel_size[1]
    ho = _out_size(h, kernel_size[0], stride[0], padding[0], dilation[0])
    wo = _out_size(w, kernel_size[1], stride[1], padding[1], dilation[1])
    # Positions need at least float32: in half precision a 160-wide map
    # would be sampled up to 0.1 px off.
    dtype = torch.promote_types(x.dtype, torch.float32)
    gy, gx = _reference_grid(h, w, ho, wo, kernel_size, stride, padding,
                             dilation, dtype, x.device)
    off = offset.reshape(b, groups, k, 2, ho, wo).to(dtype)
    # A pixel offset d moves a normalized coordinate by 2 d / size.
    grid_y = gy + off[:, :, :, 0] * (2.0 / h)
    grid_x = gx + off[:, :, :, 1] * (2.0 / w)
    grid = torch.stack((grid_x, grid_y), dim=-1)  # (B, G, K, Ho, Wo, 2)
    grid = grid.view(b * groups, k, ho * wo, 2)
    value = x.reshape(b * groups, c // groups, h, w).to(dtype)
    samples = F.grid_sample(
        value, grid, mode='bilinear', padding_mode='zeros',
        align_corners=False)
    return samples.to(x.dtype)


def dcnv3_core(x: Tensor,
               offset: Tensor,
               mask: Tensor,
               kernel_size: IntPair = 3,
               stride: IntPair = 1,
               padding: IntPair = 1,
               dilation: IntPair = 1,
               groups: int = 1) -> Tensor:
    """Modulated deformable aggregation, ``sum_k m_g^k x_g(r0+r_k+dr_g^k)``.

    This is eq. (y(r0)) without the projection ``w_g``, which the caller
    applies as a 1x1 convolution (it is shared by all kernel points).

    Args:
        x (Tensor): Input (the projected value), ``(B, C, H, W)``.
        offset (Tensor): ``(B, G*K*2, Ho, Wo)``, in pixels.
        mask (Tensor): ``(B, G*K, Ho, Wo)`` modulation scalars.
        kernel_size, stride, padding, dilation: Of the regular kernel.
        groups (int): ``G``.

    Returns:
        Tensor: ``(B, C, Ho, Wo)``.
    """
    ks, st = _pair(kernel_size, 'kernel_size'), _pair(stride, 'stride')
    pd, dl = _pair(padding, 'padding'), _pair(dilation, 'dilation')
    ho, wo = _check_inputs(x, offset, mask, ks, st, pd, dl, groups)
    b, c = x.shape[:2]
    samples = deform_sample(x, offset, ks, st, pd, dl, groups)
    weights = mask.reshape(b * groups, 1, ks[0] * ks[1], ho * wo)
    return (samples * weights).sum(dim=2).view(b, c, ho, wo)


def modulated_deform_conv2d_pytorch(x: Tensor,
                                    offset: Tensor,
                                    mask: Optional[Tensor],
                                    weight: Tensor,
                                    bias: Optional[Tensor] = None,
                                    stride: IntPair = 1,
                                    padding: IntPair = 0,
                                    dilation: IntPair = 1,
                                    groups: int = 1,
                                    deform_groups: int = 1) -> Tensor:
    """DCNv2 (one weight per kernel point), same maths as mmcv's op.

    With ``mask=None`` it is DCNv1 (mmcv's ``deform_conv2d``: unmodulated samples).

    Args:
        x (Tensor): ``(B, Cin, H, W)``.
        offset (Tensor): ``(B, deform_groups*K*2, Ho, Wo)``.
        mask (Tensor, optional): ``(B, deform_groups*K, Ho, Wo)``; None: no modulation.
        weight (Tensor): ``(Cout, Cin // groups, kh, kw)``.
        bias (Tensor, optional): ``(Cout,)``.
        stride, padding, dilation: Of the regular kernel.
        groups (int): Convolution groups (channel groups of ``weight``).
        deform_groups (int): Offset groups.

    Returns:
        Tensor: ``(B, Cout, Ho, Wo)``.
    """
    ks = (weight.shape[2], weight.shape[3])
    st, pd = _pair(stride, 'stride'), _pair(padding, 'padding')
    dl = _pair(dilation, 'dilation')
    ho, wo = _check_inputs(x, offset, mask, ks, st, pd, dl, deform_groups)
    b, cin = x.shape[:2]
    cout = weight.shape[0]
    if cin % groups or cout % groups or weight.shape[1] * groups != cin:
        raise ValueError(f'deformable conv: weight {tuple(weight.shape)} does '
                         f'not fit {cin} input channels in {groups} groups')
    k = ks[0] * ks[1]
    samples = deform_sample(x, offset, ks, st, pd, dl, deform_groups)
    cols = samples if mask is None else \
        samples * mask.reshape(b * deform_groups, 1, k, ho * wo)
    # (B, Cin*K, HoWo) with (channel, kernel point) order, as in weight.
    cols = cols.reshape(b, groups, (cin // groups) * k, ho * wo)
    out = torch.matmul(weight.reshape(groups, cout // groups, -1), cols)
    out = out.reshape(b, cout, ho, wo)
    if bias is not None:
        out = out + bias.view(1, cout, 1, 1)
    return out


def mmcv_dcn_available(device: Union[str, torch.device] = 'cpu') -> bool:
    """Whether mmcv's compiled modulated deformable conv runs on ``device``."""
    try:
        from mmcv.ops import get_compiling_cuda_version
        from mmcv.ops import modulated_deform_conv2d  # noqa: F401
    except (ImportError, OSError):
        return False
    kind = torch.device(device).type
    if kind == 'cuda':
        # A CPU-only mmcv build has no CUDA kernels for the op.
        return get_compiling_cuda_version() != 'not available'
    return kind == 'cpu'


def dcnv3_core_mmcv(x: Tensor,
                    offset: Tensor,
                    mask: Tensor,
                    kernel_size: IntPair = 3,
                    stride: IntPair = 1,
                    padding: IntPair = 1,
                    dilation: IntPair = 1,
                    groups: int = 1) -> Tensor:
    """:func:`dcnv3_core` computed by mmcv's compiled kernel.

    A depthwise modulated deformable conv with all-one weights sums the
    modulated samples of each channel, which is exactly the DCNv3 core.
    Same arguments and result as :func:`dcnv3_core`.
    """
    from mmcv.ops import modulated_deform_conv2d
    ks, st = _pair(kernel_size, 'kernel_size'), _pair(stride, 'stride')
    pd, dl = _pair(padding, 'padding'), _pair(dilation, 'dilation')
    _check_inputs(x, offset, mask, ks, st, pd, dl, groups)
    c = x.shape[1]
    ones = x.new_ones(c, 1, ks[0], ks[1])
    return modulated_deform_conv2d(x, offset.contiguous(), mask.contiguous(),
                                   ones, None, st, pd, dl, c, groups)


class LayerNorm2d(nn.LayerNorm):
    """LayerNorm over the channels of a ``(B, C, H, W)`` map."""

    def forward(self, x: Tensor) -> Tensor:
        return super().forward(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


@MODELS.register_module()
class DCNv3(BaseModule):
    """DCNv3-style deformable convolution (InternImage), NCHW in and out.

    ``value = W_in x``; a depthwise conv + LayerNorm + GELU on ``x`` predicts
    per-group offsets and modulation (softmax over the K points of a group,
    as in DCNv3); :func:`dcnv3_core` aggregates and ``W_out`` applies the
    group projections ``w_g``. Offsets start at zero (regular grid) and the
    modulation uniform, so training starts from an ordinary convolution.

    Args:
        channels (int): Input and output channels ``C``.
        kernel_size (int): Kernel size. Defaults to 3.
        stride (int): Stride. Defaults to 1.
        padding (int, optional): Defaults to ``dilation * (kernel_size-1)//2``.
        dilation (int): Dilation. Defaults to 1.
        groups (int): Offset groups ``G``, must divide ``C``. Defaults to 4.
        offset_scale (float): Multiplies the predicted offsets. Defaults to 1.
        dw_kernel_size (int): Kernel of the offset branch's depthwise conv.
        modulation (str): ``'softmax'`` (DCNv3), ``'sigmoid'`` (DCNv2).
        impl (str): ``'pytorch'`` (grid_sample; the default, fastest on CPU
            in benchmarks/deformable_conv.py) or ``'mmcv'`` (mmcv's compiled
            kernel for the core, same result; needs mmcv built with ops and,
            on GPU, with CUDA).
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 channels: int,
                 kernel_size: int = 3,
                 stride: int = 1,
                 padding: Optional[int] = None,
                 dilation: int = 1,
                 groups: int = 4,
                 offset_scale: float = 1.0,
                 dw_kernel_size: int = 3,
                 modulation: str = 'softmax',
                 impl: str = 'pytorch',
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg=init_cfg)
        if channels % groups:
            raise ValueError(f'DCNv3: channels ({channels}) must be divisible'
                             f' by groups ({groups})')
        if modulation not in ('softmax', 'sigmoid'):
            raise ValueError(f"DCNv3: modulation must be 'softmax' or "
                             f"'sigmoid', got {modulation!r}")
        if impl not in ('pytorch', 'mmcv'):
            raise ValueError(f"DCNv3: impl must be 'pytorch' or 'mmcv', "
                             f"got {impl!r}")
        if impl == 'mmcv' and not mmcv_dcn_available():
            raise ValueError("DCNv3: impl='mmcv' needs mmcv built with ops "
                             '(mmcv.ops.modulated_deform_conv2d)')
        self.channels = channels
        self.kernel_size = kernel_size
        self.stride = stride
        self.dilation = dilation
        self.padding = (dilation * (kernel_size - 1) // 2
                        if padding is None else padding)
        self.groups = groups
        self.offset_scale = offset_scale
        self.modulation = modulation
        self.impl = impl
        k = kernel_size * kernel_size
        self.input_proj = nn.Conv2d(channels, channels, 1)
        self.offset_branch = nn.Sequential(
            nn.Conv2d(
                channels,
                channels,
                dw_kernel_size,
                stride=stride,
                padding=(dw_kernel_size - 1) // 2,
                groups=channels), LayerNorm2d(channels), nn.GELU())
        self.offset = nn.Conv2d(channels, groups * k * 2, 1)
        self.mask = nn.Conv2d(channels, groups * k, 1)
        self.output_proj = nn.Conv2d(channels, channels, 1)
        self._reset_parameters()

    def _reset_parameters(self) -> None:
        nn.init.zeros_(self.offset.weight)
        nn.init.zeros_(self.offset.bias)
        nn.init.zeros_(self.mask.weight)
        nn.init.zeros_(self.mask.bias)
        for proj in (self.input_proj, self.output_proj):
            nn.init.xavier_uniform_(proj.weight)
            nn.init.zeros_(proj.bias)

    def init_weights(self) -> None:
        """Apply ``init_cfg``, then restore the zero-offset start."""
        super().init_weights()
        self._reset_parameters()

    def _core(self, value: Tensor, offset: Tensor, mask: Tensor) -> Tensor:
        if self.impl == 'mmcv' and not mmcv_dcn_available(value.device):
            raise ValueError(f"DCNv3(impl='mmcv'): this mmcv build has no "
                             f'kernel for {value.device.type} tensors; use '
                             f"impl='pytorch'")
        core = dcnv3_core_mmcv if self.impl == 'mmcv' else dcnv3_core
        return core(value, offset, mask, self.kernel_size, self.stride,
                    self.padding, self.dilation, self.groups)

    def forward(self, x: Tensor) -> Tensor:
        """Args: x ``(B, C, H, W)``. Returns ``(B, C, Ho, Wo)``."""
        b = x.shape[0]
        k = self.kernel_size * self.kernel_size
        value = self.input_proj(x)
        feat = self.offset_branch(x)
        offset = self.offset(feat) * self.offset_scale
        mask = self.mask(feat)
        ho, wo = mask.shape[-2:]
        if self.modulation == 'softmax':
            mask = mask.view(b, self.groups, k, ho, wo).softmax(dim=2)
            mask = mask.view(b, self.groups * k, ho, wo)
        else:
            mask = mask.sigmoid()
        return self.output_proj(self._core(value, offset, mask))


@MODELS.register_module()
class DCNv3Block(BaseModule):
    """Residual DCNv3 block: ``x + norm(DCNv3(x))`` (InternImage post-norm).

    Args:
        channels (int): ``C``, kept.
        groups (int): Offset groups of the DCNv3.
        kernel_size (int): DCNv3 kernel. Defaults to 3.
        norm_cfg (dict): Norm after the DCNv3. Defaults to BN.
        dcn_cfg (dict, optional): Further :class:`DCNv3` arguments.
        init_cfg (dict, optional): mmengine init config.
    """

    def __init__(self,
                 channels: int,
                 groups: int = 4,
                 kernel_size: int = 3,
                 norm_cfg: dict = dict(type='BN', eps=1e-3, momentum=0.01),
                 dcn_cfg: Optional[dict] = None,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg=init_cfg)
        from mmcv.cnn import build_norm_layer
        self.dcn = DCNv3(
            channels, kernel_size=kernel_size, groups=groups,
            **(dcn_cfg or {}))
        self.norm = build_norm_layer(norm_cfg, channels)[1]

    def forward(self, x: Tensor) -> Tensor:
        """Args: x ``(B, C, H, W)``. Returns ``(B, C, H, W)``."""
        return x + self.norm(self.dcn(x))
