"""Info files with matching model outputs for the ``Talk2RadarMetric`` tests, and a runner."""

import math

import mmengine
import numpy as np
import torch
from mmdet3d.registry import METRICS
from mmdet3d.structures import (
    CameraInstance3DBoxes,
    Det3DDataSample,
    LiDARInstance3DBoxes,
    points_cam2img,
)
from mmengine.evaluator import Evaluator
from mmengine.structures import InstanceData

from t2r_plugin.datasets.prompt_tags import infer_prompt_tags
from t2r_plugin.io.geometry import camera_to_sensor_boxes

CLASSES = ['Pedestrian', 'Cyclist', 'Car']
DIMS = {'Car': (4.2, 1.6, 1.8), 'Pedestrian': (0.7, 1.7, 0.6), 'Cyclist': (1.8, 1.7, 0.6)}
P2 = np.array([[1495.47, 0, 961.27, 0], [0, 1495.47, 624.90, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
PROMPTS = [
    'the car on the left moving away from us',
    'pedestrians about 10 meters ahead',
    'the cyclist riding at 5 m/s',
    'objects on the right side',
]


def lidar2cam():
    axes = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], dtype=float)
    c, s = np.cos(0.015), np.sin(0.015)
    out = np.eye(4)
    out[:3, :3] = axes @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    out[:3, 3] = [0.05, 0.9, 1.4]
    return out


def image_box(cam_box):
    uv = points_cam2img(
        CameraInstance3DBoxes(torch.tensor([cam_box], dtype=torch.float32)).corners[0],
        torch.tensor(P2, dtype=torch.float32),
    ).numpy()
    lo, hi = np.maximum(uv.min(0), 0), np.minimum(uv.max(0), [1936, 1216])
    return [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])]


def make_infos(path, num_frames=48, prompts_per_frame=1, seed=0):
    """An info file (docs/info_format.md) and the matching model outputs."""
    rng = np.random.default_rng(seed)
    rt = lidar2cam()
    data_list, samples = [], []
    for f in range(num_frames):
        for k in range(prompts_per_frame):
            idx = len(data_list)
            instances = []
            for _ in range(int(rng.integers(1, 4))):
                name = str(rng.choice(['Car', 'Pedestrian', 'Cyclist', 'Car', 'Van']))
                length, h, w = DIMS.get(name, (4.8, 2.0, 1.9))
                box = [
                    float(rng.uniform(-7, 7)),
                    1.6,
                    float(rng.uniform(5, 45)),
                    length,
                    h,
                    w,
                    float(rng.uniform(-np.pi, np.pi)),
                ]
                instances.append(
                    dict(
                        name=name,
                        bbox=image_box(box),
                        bbox_3d=box,
                        truncated=0.0,
                        occluded=0,
                        alpha=box[6] - math.atan2(box[0], box[2]),
                        score=0.0,
                        bbox_label=CLASSES.index(name) if name in CLASSES else -1,
                    )
                )
            if rng.random() < 0.2:
                instances.append(
                    dict(
                        name='DontCare',
                        bbox=[10.0, 500.0, 200.0, 700.0],
                        bbox_3d=[-1000, -1000, -1000, -1, -1, -1, -10],
                        truncated=-1,
                        occluded=-1,
                        alpha=-10,
                    )
                )
            info = dict(
                sample_idx=idx,
                frame_id=f'{f:05d}',
                prompt_id=f'{f:05d}_{k}',
                prompt=PROMPTS[idx % len(PROMPTS)],
                images=dict(
                    CAM2=dict(
                        img_path=None,
                        height=1216,
                        width=1936,
                        cam2img=P2.tolist(),
                        lidar2cam=rt.tolist(),
                        lidar2img=(P2 @ rt).tolist(),
                    )
                ),
                instances=instances,
            )
            if idx % 2 == 0:  # the others fall back to the keyword rule
                info['prompt_tags'] = infer_prompt_tags(info['prompt'])
            data_list.append(info)
            boxes, scores, labels = [], [], []
            for inst in instances:
                if inst['name'] not in CLASSES or rng.random() < 0.15:
                    continue
                box = (
                    np.array(inst['bbox_3d'])
                    + np.r_[rng.normal(0, 0.25, 3), 0, 0, 0, rng.normal(0, 0.2)]
                )
                boxes.append(box)
                scores.append(rng.random())
                labels.append(CLASSES.index(inst['name']))
            if rng.random() < 0.5:
                boxes.append([rng.uniform(-8, 8), 1.6, rng.uniform(4, 40), 4.0, 1.5, 1.8, 0.0])
                scores.append(rng.random())
                labels.append(2)
            lidar = camera_to_sensor_boxes(np.array(boxes).reshape(-1, 7), rt)  # the datasets'
            sample = Det3DDataSample(metainfo=dict(sample_idx=idx))
            sample.pred_instances_3d = InstanceData(
                bboxes_3d=LiDARInstance3DBoxes(torch.tensor(lidar, dtype=torch.float32)),
                labels_3d=torch.tensor(labels),
                scores_3d=torch.tensor(scores, dtype=torch.float32),
            )
            samples.append(sample)
    mmengine.dump(
        dict(metainfo=dict(dataset='Talk2Radar', classes=CLASSES), data_list=data_list), path
    )
    return samples


def run_metric(samples, batch=8, **cfg):
    evaluator = Evaluator(METRICS.build(dict(type='Talk2RadarMetric', **cfg)))
    evaluator.dataset_meta = dict(classes=CLASSES)
    for i in range(0, len(samples), batch):
        evaluator.process(data_samples=samples[i : i + batch])
    return evaluator.evaluate(len(samples))
