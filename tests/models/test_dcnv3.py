"""DCNv3-style deformable convolution: exact special cases, gradients, and
agreement with mmcv's compiled modulated deformable convolution."""

import importlib.util
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from t2r_plugin.models.layers import (
    dcnv3_core,
    dcnv3_core_mmcv,
    mmcv_dcn_available,
    modulated_deform_conv2d_pytorch,
)
from t2r_plugin.models.necks import DCNv3

needs_mmcv = pytest.mark.skipif(not mmcv_dcn_available('cpu'), reason='mmcv built without ops')

# (kernel, stride, padding, dilation)
GEOMETRIES = [(3, 1, 1, 1), (3, 2, 1, 1), (3, 1, 2, 2), (1, 1, 0, 1), (5, 2, 2, 1)]


def out_size(n, k, s, p, d):
    return (n + 2 * p - d * (k - 1) - 1) // s + 1


def zeros_and_ones(b, groups, k, ho, wo, dtype=torch.float64):
    offset = torch.zeros(b, groups * k * k * 2, ho, wo, dtype=dtype)
    mask = torch.ones(b, groups * k * k, ho, wo, dtype=dtype)
    return offset, mask


def shift_offsets(b, shifts, k, ho, wo, dtype=torch.float64):
    """Offsets moving every kernel point of group g by ``shifts[g]``."""
    off = torch.zeros(b, len(shifts), k * k, 2, ho, wo, dtype=dtype)
    for g, (dy, dx) in enumerate(shifts):
        off[:, g, :, 0] = dy
        off[:, g, :, 1] = dx
    return off.view(b, -1, ho, wo)


def shifted_input(x, shifts, pad):
    """Zero-padded input whose channel group g is read ``shifts[g]`` away:
    a plain conv with padding 0 on it is the shifted convolution."""
    b, c, h, w = x.shape
    big = pad + max(max(abs(dy), abs(dx)) for dy, dx in shifts)
    xp = F.pad(x, (big, big, big, big))
    cg = c // len(shifts)
    parts = []
    for g, (dy, dx) in enumerate(shifts):
        r0, c0 = big - pad + dy, big - pad + dx
        parts.append(xp[:, g * cg : (g + 1) * cg, r0 : r0 + h + 2 * pad, c0 : c0 + w + 2 * pad])
    return torch.cat(parts, dim=1)


def random_offsets(b, groups, k, ho, wo, scale=2.5, seed=0):
    gen = torch.Generator().manual_seed(seed)
    offset = torch.randn(b, groups * k * k * 2, ho, wo, generator=gen) * scale
    mask = torch.rand(b, groups * k * k, ho, wo, generator=gen)
    return offset.double(), mask.double()


@pytest.mark.parametrize('k,s,p,d', GEOMETRIES)
@pytest.mark.parametrize('groups,deform_groups', [(1, 1), (2, 2), (4, 2)])
def test_zero_offsets_unit_mask_is_grouped_conv(k, s, p, d, groups, deform_groups):
    torch.manual_seed(0)
    x = torch.randn(2, 8, 9, 7, dtype=torch.float64)
    weight = torch.randn(12, 8 // groups, k, k, dtype=torch.float64)
    bias = torch.randn(12, dtype=torch.float64)
    ho, wo = out_size(9, k, s, p, d), out_size(7, k, s, p, d)
    offset, mask = zeros_and_ones(2, deform_groups, k, ho, wo)
    got = modulated_deform_conv2d_pytorch(
        x, offset, mask, weight, bias, s, p, d, groups, deform_groups
    )
    want = F.conv2d(x, weight, bias, s, p, d, groups)
    torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize('k,s,p,d', GEOMETRIES)
def test_dcnv3_core_zero_offsets_is_depthwise_box_conv(k, s, p, d):
    torch.manual_seed(1)
    x = torch.randn(2, 8, 9, 7, dtype=torch.float64)
    ho, wo = out_size(9, k, s, p, d), out_size(7, k, s, p, d)
    offset, mask = zeros_and_ones(2, 4, k, ho, wo)
    got = dcnv3_core(x, offset, mask, k, s, p, d, groups=4)
    ones = torch.ones(8, 1, k, k, dtype=torch.float64)
    torch.testing.assert_close(got, F.conv2d(x, ones, None, s, p, d, 8))


def test_dcnv3_module_at_init_is_an_ordinary_conv():
    """Zero offsets and uniform softmax modulation: y = W_out box(W_in x)/K."""
    torch.manual_seed(2)
    dcn = DCNv3(8, groups=2).double()
    torch.nn.init.normal_(dcn.input_proj.bias)
    torch.nn.init.normal_(dcn.output_proj.bias)
    x = torch.randn(2, 8, 6, 5, dtype=torch.float64)
    value = dcn.input_proj(x)
    box = F.conv2d(value, torch.full((8, 1, 3, 3), 1 / 9.0).double(), padding=1, groups=8)
    torch.testing.assert_close(dcn(x), dcn.output_proj(box))


@pytest.mark.parametrize('shifts', [[(1, 0), (1, 0)], [(0, -2), (3, 1)], [(-1, -1), (2, 2)]])
@pytest.mark.parametrize('k,s,p,d', [(3, 1, 1, 1), (3, 2, 1, 1), (3, 1, 2, 2)])
def test_integer_offset_is_shifted_conv(shifts, k, s, p, d):
    torch.manual_seed(3)
    x = torch.randn(2, 6, 8, 9, dtype=torch.float64)
    weight = torch.randn(5, 6, k, k, dtype=torch.float64)
    ho, wo = out_size(8, k, s, p, d), out_size(9, k, s, p, d)
    offset = shift_offsets(2, shifts, k, ho, wo)
    mask = torch.ones(2, len(shifts) * k * k, ho, wo, dtype=torch.float64)
    got = modulated_deform_conv2d_pytorch(x, offset, mask, weight, None, s, p, d, 1, len(shifts))
    want = F.conv2d(shifted_input(x, shifts, p), weight, None, s, 0, d)
    torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)


def test_dcnv3_module_integer_offset_is_shifted_conv():
    """Offsets set through the module's offset head (layout check)."""
    torch.manual_seed(4)
    shifts = [(2, -1), (0, 1)]
    dcn = DCNv3(8, groups=2).double()
    with torch.no_grad():
        dcn.offset.bias.copy_(shift_offsets(1, shifts, 3, 1, 1).flatten())
    x = torch.randn(2, 8, 7, 6, dtype=torch.float64)
    value = shifted_input(dcn.input_proj(x), shifts, 1)
    box = F.conv2d(value, torch.full((8, 1, 3, 3), 1 / 9.0).double(), groups=8)
    torch.testing.assert_close(dcn(x), dcn.output_proj(box))


def test_gradients_reach_offsets_and_modulation():
    x = torch.randn(1, 4, 5, 6, dtype=torch.float64, requires_grad=True)
    offset, mask = random_offsets(1, 2, 3, 5, 6, scale=1.5)
    offset.requires_grad_(True)
    mask.requires_grad_(True)
    weight = torch.randn(3, 4, 3, 3, dtype=torch.float64, requires_grad=True)

    def dcn2(x, offset, mask, weight):
        return modulated_deform_conv2d_pytorch(x, offset, mask, weight, None, 1, 1, 1, 1, 2)

    def core(x, offset, mask):
        return dcnv3_core(x, offset, mask, 3, 1, 1, 1, 2)

    assert torch.autograd.gradcheck(dcn2, (x, offset, mask, weight))
    assert torch.autograd.gradcheck(core, (x, offset, mask))
    core(x, offset, mask).square().sum().backward()
    assert offset.grad.abs().sum() > 0 and mask.grad.abs().sum() > 0


def test_module_gradients_reach_offset_and_mask_heads():
    torch.manual_seed(5)
    dcn = DCNv3(8, groups=2)
    torch.nn.init.normal_(dcn.offset.weight, std=0.1)
    x = torch.randn(2, 8, 6, 6)
    dcn(x).square().sum().backward()
    for name, param in dcn.named_parameters():
        assert param.grad is not None and torch.isfinite(param.grad).all()
        assert param.grad.abs().sum() > 0, name


@pytest.mark.parametrize(
    'kwargs,out_hw',
    [
        (dict(stride=2), (5, 4)),
        (dict(kernel_size=5, dilation=2, modulation='sigmoid'), (9, 8)),
    ],
)
def test_module_strides_and_options(kwargs, out_hw):
    dcn = DCNv3(16, groups=4, **kwargs)
    assert dcn(torch.randn(2, 16, 9, 8)).shape == (2, 16, *out_hw)


def test_shape_errors_are_clear():
    x = torch.randn(1, 8, 6, 6)
    offset, mask = zeros_and_ones(1, 2, 3, 6, 6, torch.float32)
    with pytest.raises(ValueError, match='offset must have shape'):
        dcnv3_core(x, offset[:, :-1], mask, groups=2)
    with pytest.raises(ValueError, match='mask must have shape'):
        dcnv3_core(x, offset, mask[:, :, :-1], groups=2)
    with pytest.raises(ValueError, match='cannot be split into 3 groups'):
        dcnv3_core(x, offset, mask, groups=3)
    with pytest.raises(ValueError, match='divisible by groups'):
        DCNv3(10, groups=4)
    with pytest.raises(ValueError, match="impl must be 'pytorch' or 'mmcv'"):
        DCNv3(8, groups=2, impl='cuda')


def test_registered_in_mmdet3d_models():
    from mmdet3d.registry import MODELS

    dcn = MODELS.build(dict(type='DCNv3', channels=8, groups=2))
    assert dcn(torch.randn(1, 8, 5, 5)).shape == (1, 8, 5, 5)
    block = MODELS.build(dict(type='DCNv3Block', channels=8, groups=2))
    assert block(torch.randn(2, 8, 5, 5)).shape == (2, 8, 5, 5)


def test_benchmark_naive_formulation_agrees():
    """The benchmark's baseline computes the same y as ours."""
    root = Path(__file__).resolve().parents[2]
    path = root / 'benchmarks' / 'deformable_conv.py'
    spec = importlib.util.spec_from_file_location('bench_dcn', path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    inputs = bench.make_inputs(2, 32, 9, 11, 2, 'cpu')
    torch.testing.assert_close(
        bench.naive_dcnv3(groups=2, **inputs), bench.ours(groups=2, **inputs), rtol=1e-4, atol=1e-5
    )
    if mmcv_dcn_available('cpu'):
        torch.testing.assert_close(
            bench.make_mmcv_dcn(inputs, 2)(groups=2, **inputs),
            bench.ours(groups=2, **inputs),
            rtol=1e-4,
            atol=1e-5,
        )


@needs_mmcv
@pytest.mark.parametrize('k,s,p,d', GEOMETRIES)
@pytest.mark.parametrize('groups,deform_groups', [(1, 1), (1, 2), (2, 4)])
def test_matches_mmcv_modulated_deform_conv(k, s, p, d, groups, deform_groups):
    """Fractional offsets, many samples outside the map: values and grads."""
    from mmcv.ops import modulated_deform_conv2d

    torch.manual_seed(6)
    x = torch.randn(2, 8, 9, 7, dtype=torch.float64)
    weight = torch.randn(6, 8 // groups, k, k, dtype=torch.float64)
    bias = torch.randn(6, dtype=torch.float64)
    ho, wo = out_size(9, k, s, p, d), out_size(7, k, s, p, d)
    offset, mask = random_offsets(2, deform_groups, k, ho, wo, scale=3.0)
    args = [t.clone().requires_grad_(True) for t in (x, offset, mask, weight, bias)]
    mine = [t.detach().clone().requires_grad_(True) for t in args]
    want = modulated_deform_conv2d(*args, s, p, d, groups, deform_groups)
    got = modulated_deform_conv2d_pytorch(*mine, s, p, d, groups, deform_groups)
    torch.testing.assert_close(got, want, rtol=1e-9, atol=1e-9)
    grad_out = torch.randn_like(want)
    want.backward(grad_out)
    got.backward(grad_out)
    for a, b in zip(mine, args, strict=True):
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-7, atol=1e-7)


@needs_mmcv
def test_dcnv3_equals_mmcv_dcn_with_tied_weights():
    """DCNv3's y(r0) is DCNv2 whose K weights are all w_g: the setting in
    which the benchmark compares them."""
    from mmcv.ops import ModulatedDeformConv2d

    torch.manual_seed(7)
    channels, groups = 16, 4
    w_out = torch.randn(channels, channels)
    b_out = torch.randn(channels)
    x = torch.randn(2, channels, 10, 12)
    offset, mask = random_offsets(2, groups, 3, 10, 12)
    offset, mask = offset.float(), mask.float()
    ours = F.conv2d(dcnv3_core(x, offset, mask, 3, 1, 1, 1, groups), w_out[:, :, None, None], b_out)
    ref = ModulatedDeformConv2d(channels, channels, 3, padding=1, deform_groups=groups, bias=True)
    with torch.no_grad():
        ref.weight.copy_(w_out[:, :, None, None].expand_as(ref.weight))
        ref.bias.copy_(b_out)
    torch.testing.assert_close(ours, ref(x, offset, mask), rtol=1e-4, atol=1e-4)


@needs_mmcv
def test_mmcv_core_path_equals_pytorch_path():
    torch.manual_seed(8)
    x = torch.randn(2, 8, 7, 9, dtype=torch.float64, requires_grad=True)
    offset, mask = random_offsets(2, 2, 3, 7, 9)
    offset.requires_grad_(True)
    got = dcnv3_core_mmcv(x, offset, mask, 3, 1, 1, 1, 2)
    want = dcnv3_core(x, offset, mask, 3, 1, 1, 1, 2)
    torch.testing.assert_close(got, want, rtol=1e-9, atol=1e-9)
    g1 = torch.autograd.grad(got.sum(), (x, offset))
    g2 = torch.autograd.grad(want.sum(), (x, offset))
    for a, b in zip(g1, g2, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-7, atol=1e-7)

    dcn = DCNv3(8, groups=2, impl='pytorch')
    torch.nn.init.normal_(dcn.offset.weight, std=0.5)
    fast = DCNv3(8, groups=2, impl='mmcv')
    fast.load_state_dict(dcn.state_dict())
    xf = torch.randn(1, 8, 6, 6)
    torch.testing.assert_close(fast(xf), dcn(xf), rtol=1e-4, atol=1e-5)
