# Talk2Radar on single-scan 4D radar (VoD `radar`), the paper's Radar1 setting.
# Same points (x, y, z, RCS, v_r, v_r_compensated, time), pipelines and metric as Radar5;
# only the point folder differs.
#
# Data: `t2r create-data --root data/talk2radar --sensor radar --out data/talk2radar/radar`.
_base_ = ['./talk2radar-radar5.py']

sensor = 'radar'
info_prefix = 'radar/'
data_root = 'data/talk2radar/'
train_dataloader = dict(dataset=dict(ann_file=info_prefix + 'talk2radar_infos_train.pkl'))
val_dataloader = dict(dataset=dict(ann_file=info_prefix + 'talk2radar_infos_val.pkl'))
test_dataloader = dict(dataset=dict(ann_file=info_prefix + 'talk2radar_infos_test.pkl'))
val_evaluator = dict(ann_file=data_root + info_prefix + 'talk2radar_infos_val.pkl')
test_evaluator = dict(ann_file=data_root + info_prefix + 'talk2radar_infos_test.pkl')
