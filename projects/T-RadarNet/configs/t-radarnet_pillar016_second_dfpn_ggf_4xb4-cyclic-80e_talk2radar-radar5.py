# T-RadarNet, Radar5, trained with the authors' public recipe instead of the paper's text:
# the cyclic schedule (learning rate 1e-3 -> 1e-2 by epoch 32 -> 1e-7 at 80, AdamW beta1
# cycled against it) on the train set repeated twice per epoch (their `RepeatDataset`,
# times=2), so an "epoch" here is two passes.
_base_ = [
    '../../../configs/_base_/models/t-radarnet_pillar016_second_dfpn_ggf_talk2radar.py',
    '../../../configs/_base_/schedules/adamw-cyclic-80e.py',
    '../../../configs/_base_/default_runtime.py',
]

model = dict(text_encoder=dict(model_name_or_path='albert/albert-base-v2'))

# Flip only, as the authors train: the dataset base's pipeline.
train_dataloader = dict(
    dataset=dict(
        _delete_=True,
        type='RepeatDataset',
        times=2,
        dataset=_base_.train_dataloader.dataset,
    )
)

# The paper's evaluation: test evaluates the labelled val split.
test_dataloader = dict(dataset=dict(ann_file=_base_.info_prefix + 'talk2radar_infos_val.pkl'))
