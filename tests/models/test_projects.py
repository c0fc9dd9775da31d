"""projects/T-RadarNet: every config builds; the main config has the paper's settings (text
encoder, augmentation, evaluation split, schedules); the model trains a step and predicts per
prompt on frames from the real Talk2Radar pipeline.

The paper configs name ALBERT / RoBERTa by their Hugging Face hub ids; offline, the tests point
them at tiny models of the same families (``tiny_albert`` / ``tiny_roberta`` fixtures,
``t2r_plugin.testing.use_text_model``), as a user with a local copy would.
"""

import pytest
import torch
from huggingface_hub import constants
from mmdet3d.registry import DATASETS, MODELS
from mmengine.config import Config
from mmengine.dataset import pseudo_collate
from mmengine.optim import OptimWrapper
from mmengine.registry import PARAM_SCHEDULERS

import t2r_plugin  # noqa: F401  (registration)
from t2r_plugin.models.text_encoders import OFFLINE_CONFIG, PAPER_TEXT_MODEL
from t2r_plugin.testing import assert_same_detections, crop_point_cloud_range, use_text_model
from tests import REPO

PROJECT = REPO / 'projects' / 'T-RadarNet'
CONFIGS = sorted(p for p in (PROJECT / 'configs').rglob('*.py') if '_base_' not in p.parts)
#: The schedule and dataset parts of the paper configs' names.
PAPER = '4xb4-cosine-80e_talk2radar'
MAIN = PROJECT / 'configs' / f't-radarnet_pillar016_second_dfpn_ggf_{PAPER}-radar5.py'
#: Hugging Face hub ids of the paper's encoders -> the tiny stand-in fixture.
HUB_MODELS = {PAPER_TEXT_MODEL: 'tiny_albert', 'FacebookAI/roberta-base': 'tiny_roberta'}
ROT_SCALE = 'PromptAwareGlobalRotScaleTrans'


def train_pipeline(cfg):
    """The training transforms' types; MultiSensorAugment stands for the ones it wraps."""
    dataset = cfg.train_dataloader.dataset
    types = []
    for t in dataset.get('pipeline') or dataset.dataset.pipeline:
        inner = t['transforms'] if t['type'] == 'MultiSensorAugment' else [t]
        types += [u['type'] for u in inner]
    return types


pytestmark = pytest.mark.usefixtures('mmdet3d_scope')


def rel(path):
    return str(path.relative_to(PROJECT))


def test_every_sensor_and_fusion_variant_has_a_config():
    names = {p.name for p in CONFIGS}
    for sensor in ('radar5', 'radar3', 'radar1', 'lidar'):
        assert f't-radarnet_pillar016_second_dfpn_ggf_{PAPER}-{sensor}.py' in names
    for fusion in ('hdp', 'mhca', 'ggf'):
        assert f'pointpillars_hv_secfpn_{fusion}_{PAPER}-radar5.py' in names
        assert f'centerpoint_voxel01_second_secfpn_{fusion}_{PAPER}-radar5.py' in names
        assert f'centerpoint_pillar016_second_secfpn_{fusion}_{PAPER}-lidar.py' in names


@pytest.mark.parametrize('path', CONFIGS, ids=rel)
def test_config_builds_its_model(path, request):
    cfg = Config.fromfile(str(path))
    assert cfg.default_scope == 'mmdet3d'
    assert 't2r_plugin' in cfg.custom_imports['imports']
    for split in ('train', 'val', 'test'):
        dataset = cfg[f'{split}_dataloader'].dataset
        assert (dataset.get('dataset') or dataset).type == 'Talk2RadarDataset'
    assert cfg.val_evaluator.type == 'Talk2RadarMetric'
    assert (
        'prompt' in cfg.test_pipeline[-1].meta_keys
        and 'prompt_id' in cfg.test_pipeline[-1].meta_keys
    )
    # The paper's protocol: `mim test` evaluates the labelled val split, except the submission
    # config, which writes predictions of the test split; flip-only augmentation unless opted in.
    test_infos = cfg.test_dataloader.dataset.ann_file
    if path.name.endswith('-test.py'):
        assert test_infos.endswith('talk2radar_infos_test.pkl')
        assert cfg.test_evaluator.format_only and cfg.test_evaluator.submission_dir
    else:
        assert test_infos == cfg.val_dataloader.dataset.ann_file
        assert test_infos.endswith('talk2radar_infos_val.pkl')
    assert (ROT_SCALE in train_pipeline(cfg)) == ('_rotscale_' in path.name)
    assert 'PromptAwareRandomFlip3D' in train_pipeline(cfg)

    enc = cfg.model.text_encoder
    if enc.type == 'HFTextEncoder':
        name = enc.model_name_or_path
        # MiniLM only where the name says so; every other config names a paper encoder by id
        assert (name is None) == ('_minilm_' in path.name), name
        if name is not None:
            use_text_model(cfg, request.getfixturevalue(HUB_MODELS[name]))
    model = MODELS.build(cfg.model)
    enc = cfg.model.get('pts_voxel_encoder') or cfg.model.get('voxel_encoder')
    channels = enc.get('in_channels', enc.get('num_features'))
    assert channels == cfg.num_point_features  # model reads what the dataset loads
    assert sum(p.numel() for p in model.text_fusion.parameters()) > 0


def test_every_paper_config_has_an_offline_minilm_variant():
    names = {p.name for p in CONFIGS}
    assert OFFLINE_CONFIG.split('/')[-1] in names  # the config the missing-model error names
    for sensor in ('radar5', 'radar3', 'radar1', 'lidar'):
        paper = Config.fromfile(
            str(PROJECT / 'configs' / f't-radarnet_pillar016_second_dfpn_ggf_{PAPER}-{sensor}.py')
        )
        offline = Config.fromfile(
            str(
                PROJECT
                / 'configs'
                / f't-radarnet_pillar016_second_dfpn_ggf_minilm_{PAPER}-{sensor}.py'
            )
        )
        assert paper.model.text_encoder.model_name_or_path == PAPER_TEXT_MODEL
        assert offline.model.text_encoder.model_name_or_path is None
        offline.model.text_encoder.model_name_or_path = PAPER_TEXT_MODEL
        assert offline.model == paper.model and offline.train_dataloader == paper.train_dataloader


def test_the_replay_config_is_the_demos_replay_form_on_the_paper_grid():
    from t2r_plugin.config_files import PHP_REPLAY_DEMO_CONFIG, config_file

    name = f't-radarnet_pillar016_second_dfpn_ggf-php{{}}_{PAPER}-radar5.py'
    replay = Config.fromfile(str(PROJECT / 'configs' / name.format('-replay')))
    php = Config.fromfile(str(PROJECT / 'configs' / name.format('')))
    demo = Config.fromfile(str(config_file(PHP_REPLAY_DEMO_CONFIG)))
    prior = replay.model.heatmap_prior
    for key in ('motion_encoder', 'motion_replay'):
        assert prior[key] == demo.model.heatmap_prior[key]
    data = replay.train_dataloader.dataset
    assert data.frame_distractors == demo.train_dataloader.dataset.frame_distractors
    # the demo's 3 x 3 / 7 x 7 windows of 0.64 m cells, at the paper's 0.32 m head cells
    assert (prior.motion_map.kernel, prior.motion_map.extremes_kernel) == (7, 13)
    del prior['motion_encoder'], prior['motion_replay'], prior.motion_map['extremes_kernel']
    prior.motion_map.kernel = 13
    data.frame_distractors = True
    assert replay.model == php.model and replay.train_dataloader == php.train_dataloader


def test_paper_config_without_the_model_fails_in_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr(constants, 'HF_HUB_CACHE', str(tmp_path / 'hub'))
    monkeypatch.setattr(constants, 'HF_HUB_OFFLINE', True)
    cfg = Config.fromfile(str(MAIN))
    with pytest.raises(FileNotFoundError) as err:
        MODELS.build(cfg.model)
    message = str(err.value)
    assert '\n' not in message and PAPER_TEXT_MODEL in message
    assert 'model.text_encoder.model_name_or_path=DIR' in message and OFFLINE_CONFIG in message


def test_main_config_has_the_paper_settings():
    cfg = Config.fromfile(str(MAIN))
    m = cfg.model
    assert (m.type, m.detector_type) == ('TextConditioned3DDetector', 'CenterPoint')
    vl = m.data_preprocessor.voxel_layer
    assert vl.point_cloud_range == [0, -25.6, -3, 51.2, 25.6, 2]
    assert vl.voxel_size == [0.16, 0.16, 5] and vl.max_num_points == 10
    enc = m.pts_voxel_encoder
    assert (enc.type, enc.feat_channels, enc.in_channels) == ('PillarFeatureNet', [64], 7)
    assert m.pts_middle_encoder.output_shape == [320, 320]
    bb = m.pts_backbone
    assert (bb.type, bb.out_channels, bb.layer_strides) == ('SECOND', [64, 128, 256], [2, 2, 2])
    assert m.fusion.stage == dict(
        type='GatedGraphFusion', k=2, graph='max_relative', text_pool='max'
    )
    assert m.fusion.get('stages') is None  # all three stages
    assert m.text_encoder == dict(
        type='HFTextEncoder', model_name_or_path=PAPER_TEXT_MODEL, max_length=30, frozen=True
    )
    neck = m.pts_neck
    assert neck.type == 'DeformableFPN' and neck.upsample_strides == [1, 2, 4]
    assert sum(neck.out_channels) == 3 * 64 == m.pts_bbox_head.in_channels
    head = m.pts_bbox_head
    assert head.separate_head.type == 'DCNSeparateHead'
    assert head.loss_cls.type == 'mmdet.GaussianFocalLoss'
    assert (head.loss_bbox.type, head.loss_bbox.loss_weight) == ('mmdet.SmoothL1Loss', 0.25)
    assert [t.class_names[0] for t in head.tasks] == cfg.class_names
    assert cfg.train_dataloader.batch_size == 4
    opt = cfg.optim_wrapper.optimizer
    assert (opt.type, opt.lr, opt.weight_decay) == ('AdamW', 1e-3, 5e-4)
    assert cfg.param_scheduler[0].type == 'CosineAnnealingLR'
    assert cfg.train_cfg.max_epochs == 80
    lidar = Config.fromfile(str(MAIN).replace('radar5', 'lidar'))
    assert lidar.model.data_preprocessor.voxel_layer.max_num_points == 32
    # augmentation as the authors train: the (prompt-aware) horizontal flip only
    assert train_pipeline(cfg)[:4] == [
        'LoadTalk2RadarPoints',
        'LoadAnnotations3D',
        'PromptAwareRandomFlip3D',
        'PointsRangeFilter',
    ]
    assert cfg.test_dataloader.dataset.ann_file == 'radar_5frames/talk2radar_infos_val.pkl'
    rotscale = Config.fromfile(str(MAIN).replace('_ggf_', '_ggf_rotscale_'))
    assert train_pipeline(rotscale)[2:4] == ['PromptAwareRandomFlip3D', ROT_SCALE]
    assert rotscale.model == cfg.model


def scheduled_values(cfg, epochs):
    """(lr, AdamW beta1) at the start of every epoch, one iteration per epoch."""
    param = torch.nn.Parameter(torch.zeros(1))
    opt = OptimWrapper(
        torch.optim.AdamW(
            [param], **{k: v for k, v in cfg.optim_wrapper.optimizer.items() if k != 'type'}
        )
    )
    schedulers = [
        PARAM_SCHEDULERS.build(dict(s, optimizer=opt), default_args=dict(epoch_length=1))
        for s in cfg.param_scheduler
    ]
    values = []
    for _ in range(epochs + 1):
        group = opt.param_groups[0]
        values.append((group['lr'], group['betas'][0]))
        opt.step()
        for s in schedulers:
            s.step()
    return values


def test_the_authors_public_recipe_is_a_second_schedule():
    cfg = Config.fromfile(str(MAIN).replace('cosine', 'cyclic'))
    paper = Config.fromfile(str(MAIN))
    assert cfg.model == paper.model
    assert cfg.train_cfg.max_epochs == 80 and cfg.train_dataloader.batch_size == 4
    repeat = cfg.train_dataloader.dataset
    assert (repeat.type, repeat.times) == ('RepeatDataset', 2)  # train set twice per epoch
    assert repeat.dataset == paper.train_dataloader.dataset
    opt = cfg.optim_wrapper.optimizer
    assert (opt.lr, opt.weight_decay, opt.betas) == (1e-3, 5e-4, (0.95, 0.99))
    values = scheduled_values(cfg, 80)
    lrs, betas = [v[0] for v in values], [v[1] for v in values]
    assert lrs[0] == pytest.approx(1e-3) and betas[0] == pytest.approx(0.95)
    # peaks at epoch 32 (mmengine's chained cosine form is exact to a fraction of a percent)
    assert max(lrs) == pytest.approx(1e-2, rel=1e-2) and lrs.index(max(lrs)) in (31, 32, 33)
    assert min(betas) == pytest.approx(0.85 / 0.95, rel=1e-3)
    assert betas.index(min(betas)) in (31, 32, 33)
    # towards 1e-7 and 1 at the end (mmengine's last step of a cosine is one step short of it)
    assert lrs[80] < 2e-5 and betas[80] > 0.999
    # the paper's cosine, for comparison: 1e-3 falling monotonically, beta1 constant
    cos = scheduled_values(paper, 80)
    assert cos[0][0] == pytest.approx(1e-3) and all(
        a[0] >= b[0] for a, b in zip(cos, cos[1:], strict=False)
    )
    assert {b for _, b in cos} == {0.95}


def test_t_radarnet_trains_and_predicts_per_prompt_on_the_real_pipeline(synthetic_set, tiny_albert):
    cfg = use_text_model(Config.fromfile(str(MAIN)), tiny_albert)
    # Crop the BEV to 12.8 m x 12.8 m (80 x 80 pillars) for CPU speed; see t2r_plugin.testing.
    crop_point_cloud_range(cfg.model, (0.0, -6.4, 12.8, 6.4), fast_test=True)
    datasets = {}
    for split in ('train', 'test'):
        ds_cfg = cfg[f'{split}_dataloader'].dataset
        ds_cfg.data_root = synthetic_set.root + '/'
        if split == 'train':
            ds_cfg.filter_empty_gt = False  # keep every prompt
        datasets[split] = DATASETS.build(ds_cfg)
    test_set = datasets['test']
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    model.eval()
    # All prompts of one frame at once: the point branch once, equal to one run per prompt
    # (raw head outputs and the final detections).
    frame = test_set[0]
    frame_id = frame['data_samples'].metainfo['frame_id']
    same_frame = [
        i for i in range(len(test_set)) if test_set.get_data_info(i)['frame_id'] == frame_id
    ]
    prompts = [test_set.get_data_info(i)['prompt'] for i in same_frame]
    assert len(prompts) == 3
    heads = []
    hook = model.pts_bbox_head.register_forward_hook(lambda m, a, out: heads.append(out))
    try:
        multi = model.predict_prompts(pseudo_collate([frame]), prompts)
        with torch.no_grad():
            singles = [model.test_step(pseudo_collate([test_set[i]]))[0] for i in same_frame]
    finally:
        hook.remove()
    batched, per_prompt = heads[0], heads[1:]
    for k, single in enumerate(per_prompt):
        for task_b, task_s in zip(batched, single, strict=True):
            for key, value in task_s[0].items():
                assert torch.allclose(task_b[0][key][k : k + 1], value, rtol=1e-4, atol=1e-4), key
    for prompt, got, want in zip(prompts, multi, singles, strict=True):
        assert got.metainfo['prompt'] == prompt
        assert len(want.pred_instances_3d.scores_3d) > 0
        assert_same_detections(got.pred_instances_3d, want.pred_instances_3d)

    # a training step on two samples of the real training pipeline
    batch = pseudo_collate([datasets['train'][0], datasets['train'][1]])
    assert all(isinstance(s.metainfo['prompt'], str) for s in batch['data_samples'])
    optim = OptimWrapper(torch.optim.AdamW(model.parameters(), lr=1e-3))
    model.train()
    log = model.train_step(batch, optim)
    assert torch.isfinite(log['loss'])

    # predictions carry the prompt they answer
    model.eval()
    with torch.no_grad():
        outs = model.test_step(pseudo_collate([test_set[0], test_set[1]]))
    for i, out in enumerate(outs):
        info = test_set.get_data_info(i)
        assert out.metainfo['prompt_id'] == info['prompt_id']
        assert out.metainfo['prompt'] == info['prompt']
        assert len(out.pred_instances_3d.scores_3d) > 0


def test_authors_text_vector_config_gates_with_the_pooler_output(tiny_albert):
    """The `ggf-pooler` config: GGF reads ALBERT's pooler_output (the authors' code), not a
    mean (what ``text_pool='pooled'`` alone gives) and not the paper's max over the tokens."""
    path = PROJECT / 'configs' / f't-radarnet_pillar016_second_dfpn_ggf-pooler_{PAPER}-radar5.py'
    cfg = use_text_model(Config.fromfile(str(path)), tiny_albert)
    paper = Config.fromfile(str(MAIN))
    assert cfg.model.fusion.stage.text_pool == 'pooled'
    assert paper.model.fusion.stage.text_pool == 'max'
    model = MODELS.build(cfg.model)
    enc = model.text_encoder
    prompts = ['the car on the left', 'a cyclist 10 m ahead moving away']
    feats = enc(prompts)
    ids, mask = enc.tokenizer(prompts, enc.device)
    with torch.no_grad():
        out = enc.encoder(input_ids=ids, attention_mask=mask.long())
    assert torch.allclose(feats.pooled, out.pooler_output)
    for stage in model.text_fusion.fusions:  # every GGF stage gates with it
        assert torch.allclose(stage.sentence_vector(feats), out.pooler_output)
    mean = (out.last_hidden_state * mask[..., None]).sum(1) / mask.sum(1, keepdim=True)
    assert not torch.allclose(feats.pooled, mean, atol=1e-3)
