# What every dataset base shares (talk2radar.py, vod.py, talk2car.py inherit it): the plugin,
# the runner, the data loaders' settings and the visualizer. A dataset base adds its dataset
# type, info files, pipelines, classes and evaluator to the loaders below (mmengine merges the
# dicts), and derives everything that depends on its pipelines or its range itself (mmengine
# evaluates this file before the base that inherits it).
#
# One key points every config at the data: `--cfg-options data_root=DIR` (or `data_root = ...`
# in a config that inherits a dataset base), for training, validation and testing alike.
# Nothing is derived from `data_root` (a value derived in a base would not follow a change made
# later): the loaders' datasets name their info files relative to it and set no `data_root`
# of their own, and `Talk2RadarRunner` (`runner_type`, honoured by `mim train` / `mim test`,
# mmdet3d's tools and `RUNNERS.build`) gives them the top-level `data_root` when the run
# starts. A `data_root` set on one loader's dataset still wins. The evaluators set no
# `ann_file`: each metric evaluates the info file of the dataset it is given.
custom_imports = dict(imports=['t2r_plugin'], allow_failed_imports=False)
runner_type = 'Talk2RadarRunner'

input_modality = dict(use_lidar=True, use_camera=False)
backend_args = None

train_dataloader = dict(
    batch_size=4,
    num_workers=2,
    persistent_workers=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    dataset=dict(
        modality=input_modality,
        filter_empty_gt=True,  # samples without an object of the configured classes
        test_mode=False,
        box_type_3d='LiDAR',
        backend_args=backend_args,
    ),
)
val_dataloader = dict(
    batch_size=1,
    num_workers=1,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(
        modality=input_modality,
        test_mode=True,
        box_type_3d='LiDAR',
        backend_args=backend_args,
    ),
)
# `mim test` evaluates the labelled val split in every dataset base (test labels are not public
# or carry no referents; an evaluation of a label-less split is refused).
test_dataloader = val_dataloader

# Pictures (camera view beside the BEV; no open3d): `mim test ... --show-dir DIR --task
# lidar_det` writes one PNG per sample (docs/visualization.md).
vis_backends = [dict(type='LocalVisBackend')]
visualizer = dict(type='Talk2RadarVisualizer', vis_backends=vis_backends, name='visualizer')
