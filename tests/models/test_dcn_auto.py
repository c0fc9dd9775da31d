"""DCNAuto / DCNv2Auto: mmcv's DCN / DCNv2 layers (parameters, state dict) that compute with
mmcv's kernel on CUDA and with PyTorch sampling on the CPU, chosen per call by the input's
device; the Talk2Radar configs use DCNAuto in CenterPoint's separate head."""

import pytest
import torch
from mmcv.cnn import build_conv_layer
from mmcv.ops import DeformConv2dPack, ModulatedDeformConv2dPack
from mmdet3d.registry import MODELS

from t2r_plugin.models.layers import DCNAuto, DCNTorch, DCNv2Auto, DCNv2Torch, mmcv_dcn_available
from t2r_plugin.testing import load_config
from tests import REPO

#: (mmcv layer, pure-PyTorch layer, device-dispatching layer)
KINDS = {
    'DCN': (DeformConv2dPack, DCNTorch, DCNAuto),
    'DCNv2': (ModulatedDeformConv2dPack, DCNv2Torch, DCNv2Auto),
}
ARGS = dict(in_channels=8, out_channels=8, kernel_size=3, padding=1, groups=4)
T_RADARNET_BASE = REPO / 'configs/_base_/models/t-radarnet_pillar016_second_dfpn_ggf_talk2radar.py'


def deformed(layer, seed=1):
    """Nonzero, per-pixel offsets (a zero-offset DCN is a plain conv)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in layer.conv_offset.parameters():
            p.copy_(torch.randn(p.shape, generator=gen, dtype=p.dtype) * 0.5)
    return layer


@pytest.mark.parametrize('kind', list(KINDS))
def test_same_parameters_and_state_dict_as_mmcv(kind):
    mmcv_cls, torch_cls, auto_cls = KINDS[kind]
    layers = []
    for cls in (mmcv_cls, torch_cls, auto_cls):
        torch.manual_seed(3)
        layers.append(cls(**ARGS))
    ref = layers[0].state_dict()
    for layer in layers[1:]:
        sd = layer.state_dict()
        assert list(sd) == list(ref)
        assert all(torch.equal(sd[k], ref[k]) for k in ref)
        assert isinstance(layer, mmcv_cls)
    # checkpoints move between the three in every direction
    for src in layers:
        deformed(src)
        for dst_cls in (mmcv_cls, torch_cls, auto_cls):
            dst = dst_cls(**ARGS)
            result = dst.load_state_dict(src.state_dict(), strict=True)
            assert not result.missing_keys and not result.unexpected_keys


@pytest.mark.parametrize('kind', list(KINDS))
def test_on_cpu_it_computes_with_pytorch_sampling_and_equals_mmcv(kind):
    mmcv_cls, torch_cls, auto_cls = KINDS[kind]
    ref = deformed(mmcv_cls(**ARGS).double())
    auto = auto_cls(**ARGS).double()
    auto.load_state_dict(ref.state_dict())
    pure = torch_cls(**ARGS).double()
    pure.load_state_dict(ref.state_dict())
    x = torch.randn(2, 8, 9, 7, dtype=torch.float64, requires_grad=True)
    assert auto.implementation_for(x) == 'pytorch'
    out = auto(x)
    assert torch.equal(out, pure(x))  # the PyTorch sampling, bit for bit
    torch.testing.assert_close(out, ref(x), rtol=1e-9, atol=1e-9)
    grad = torch.randn_like(out)
    (gx,) = torch.autograd.grad(out, x, grad)
    (gx_ref,) = torch.autograd.grad(ref(x), x, grad)
    torch.testing.assert_close(gx, gx_ref, rtol=1e-9, atol=1e-9)


@pytest.mark.skipif(not torch.cuda.is_available(), reason='needs a CUDA device')
@pytest.mark.parametrize('kind', list(KINDS))
def test_on_cuda_it_computes_with_mmcv_kernel(kind):
    mmcv_cls, _, auto_cls = KINDS[kind]
    ref = deformed(mmcv_cls(**ARGS)).cuda()
    auto = auto_cls(**ARGS).cuda()
    auto.load_state_dict(ref.state_dict())
    x = torch.randn(2, 8, 16, 16, device='cuda')
    assert auto.implementation_for(x) == ('mmcv' if mmcv_dcn_available('cuda') else 'pytorch')
    torch.testing.assert_close(auto(x), ref(x), rtol=1e-4, atol=1e-4)


def test_registered_for_build_conv_layer():
    for name, cls in (('DCNAuto', DCNAuto), ('DCNv2Auto', DCNv2Auto)):
        assert type(build_conv_layer(dict(type=name, **ARGS))) is cls


def test_t_radarnet_head_uses_it_by_default():
    model = load_config(T_RADARNET_BASE).model
    head_cfg = model.pts_bbox_head
    assert head_cfg.separate_head.dcn_config.type == 'DCNAuto'
    head = MODELS.build(dict(head_cfg, train_cfg=model.train_cfg.pts, test_cfg=model.test_cfg.pts))
    adapters = [m for m in head.modules() if isinstance(m, DeformConv2dPack)]
    assert adapters and all(type(m) is DCNAuto for m in adapters)


def _dcn_types(node):
    """Every ``dcn_config.type`` in a config dict (recursive)."""
    if isinstance(node, dict):
        found = [node['dcn_config']['type']] if isinstance(node.get('dcn_config'), dict) else []
        return found + [t for v in node.values() for t in _dcn_types(v)]
    if isinstance(node, (list, tuple)):
        return [t for v in node for t in _dcn_types(v)]
    return []


def test_every_shipped_model_with_a_deformable_head_picks_the_kernel_by_device():
    """mmcv's DCN in a shipped config would run ~10x slower on CPU (benchmarks/head_dcn.py)."""
    files = [
        p
        for root in ('configs', 'projects')
        for p in sorted((REPO / root).rglob('*.py'))
        if 'dcn_config' in p.read_text(encoding='utf-8')
    ]
    # the T-RadarNet architecture base, and through it the Talk2Radar and Talk2Car model bases
    files += [
        T_RADARNET_BASE,
        T_RADARNET_BASE.with_name('t-radarnet_pillar016_second_dfpn_ggf_talk2car.py'),
    ]
    assert len(files) >= 3
    for path in files:
        types = _dcn_types(load_config(path).model)
        assert types and set(types) <= {'DCNAuto', 'DCNv2Auto'}, (path, types)
