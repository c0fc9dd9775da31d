"""The text-conditioned stock detectors under test: their configs, CPU crops and prompts.

The crops keep every module of the stock config and only shrink the BEV range
(`t2r_plugin.testing.crop_point_cloud_range` says what is re-derived and why).
"""

#: The Talk2Radar configs of the four stock detectors made text-conditioned by config.
TEXT_CONFIGS = {
    'pointpillars': 'configs/text_conditioned/'
    'pointpillars_hv_secfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py',
    'second': 'configs/text_conditioned/'
    'second_hv_secfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py',
    'centerpoint_pillar': 'configs/text_conditioned/'
    'centerpoint_pillar02_second_secfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py',
    'centerpoint_voxel': 'configs/text_conditioned/'
    'centerpoint_voxel01_second_secfpn_ggf_minilm_4xb4-cosine-80e_talk2radar-radar5.py',
}
#: Their model sides: the stock model config through ``mmdet3d::``, made text-conditioned.
MODEL_SIDES = {
    'pointpillars': 'configs/text_conditioned/_base_/pointpillars_hv_secfpn_ggf_minilm_kitti.py',
    'second': 'configs/text_conditioned/_base_/second_hv_secfpn_ggf_minilm_kitti.py',
    'centerpoint_pillar': 'configs/text_conditioned/_base_/'
    'centerpoint_pillar02_second_secfpn_ggf_minilm_nus.py',
    'centerpoint_voxel': 'configs/text_conditioned/_base_/'
    'centerpoint_voxel01_second_secfpn_ggf_minilm_nus.py',
}
# Crops (x0, y0, x1, y1) of the Talk2Radar range; z stays. Sizes are multiples of voxel * 8
# (backbone strides).
CROPS = {
    'pointpillars': (0.0, -5.12, 10.24, 5.12),  # 64 x 64 pillars
    'second': (0.0, -3.2, 6.4, 3.2),  # 128 x 128 x 40 voxels
    'centerpoint_pillar': (0.0, -6.4, 12.8, 6.4),  # 64 x 64 pillars
    'centerpoint_voxel': (0.0, -6.4, 12.8, 6.4),  # 128 x 128 x 40 voxels
}
# Car class index (Pedestrian, Cyclist, Car) and box code size (VoD boxes: no velocity).
CAR_LABEL = {name: 2 for name in TEXT_CONFIGS}
BOX_DIM = {name: 7 for name in TEXT_CONFIGS}
PROMPTS = [
    'the car on the left moving away from us',
    'a pedestrian about 10 meters ahead standing still',
    'the cyclist approaching on the right at 4 m/s',
]
