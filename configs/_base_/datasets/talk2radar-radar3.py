# Talk2Radar on 3-scan accumulated 4D radar (VoD `radar_3_scans`), the paper's Radar3 setting.
# Same points (x, y, z, RCS, v_r, v_r_compensated, time), pipelines and metric as Radar5;
# only the point folder differs.
#
# Data: `t2r create-data --root data/talk2radar --sensor radar_3_scans --out data/talk2radar/radar_3_scans`.
_base_ = ['./talk2radar-radar5.py']

sensor = 'radar_3_scans'
info_prefix = 'radar_3_scans/'
data_root = 'data/talk2radar/'
train_dataloader = dict(dataset=dict(ann_file=info_prefix + 'talk2radar_infos_train.pkl'))
val_dataloader = dict(dataset=dict(ann_file=info_prefix + 'talk2radar_infos_val.pkl'))
test_dataloader = dict(dataset=dict(ann_file=info_prefix + 'talk2radar_infos_test.pkl'))
val_evaluator = dict(ann_file=data_root + info_prefix + 'talk2radar_infos_val.pkl')
test_evaluator = dict(ann_file=data_root + info_prefix + 'talk2radar_infos_test.pkl')
