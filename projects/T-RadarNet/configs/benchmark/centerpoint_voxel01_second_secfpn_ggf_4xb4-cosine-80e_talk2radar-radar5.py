# Benchmark row: CenterPoint (Voxel-SFPN), Radar5, GGF (Gated Graph Fusion) on the backbone stages.
_base_ = [
    '../../../../configs/_base_/models/centerpoint_voxel01_second_secfpn_ggf_talk2radar.py',
    '../../../../configs/_base_/schedules/adamw-cosine-80e.py',
    '../../../../configs/_base_/default_runtime.py',
]

# The paper's text encoder, augmentation and evaluation, as in the T-RadarNet Radar5 config:
# ALBERT base v2 by hub id (offline: `--cfg-options model.text_encoder.model_name_or_path=DIR`
# or `=None` for the packaged MiniLM), horizontal flip only, `mim test` on the labelled val.
model = dict(text_encoder=dict(model_name_or_path='albert/albert-base-v2'))
test_dataloader = dict(dataset=dict(ann_file=_base_.info_prefix + 'talk2radar_infos_val.pkl'))
