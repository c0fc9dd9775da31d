"""``Talk2RadarInferencer``: one frame, one or many prompts, boxes per prompt.

Follows mmdet3d's ``LidarDet3DInferencer`` conventions (built from a config and a checkpoint,
called on a point file or array, returns plain Python results), but takes prompts and answers
each one. Several prompts on one frame go through the model's multi-prompt path (the point
branch runs once); a text-blind detector answers every prompt with the same boxes. A
multi-sensor config (test pipeline starting with ``LoadMultiSensorPoints``) takes a cloud and a
calibration per sensor (:mod:`~t2r_plugin.apis.multi_sensor_inputs`) and says which sensors
each answer used.
"""

from __future__ import annotations

import copy
import math
import os
import unicodedata
import warnings
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch
from mmdet3d.registry import MODELS
from mmdet3d.structures import Box3DMode, Det3DDataSample, LiDARInstance3DBoxes
from mmdet3d.structures.points import get_points_type
from mmengine.config import Config
from mmengine.dataset import Compose
from mmengine.registry import init_default_scope

from t2r_plugin.apis.checkpoint import load_weights, read_state_dict
from t2r_plugin.apis.multi_sensor_inputs import SensorFrame, multi_sensor_spec, read_sensor_frame
from t2r_plugin.datasets.point_checks import check_point_layout
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import (
    REQUIRED_CALIB_KEYS,
    SINGULAR_RATIO,
    calib_to_matrices,
    read_calib,
)
from t2r_plugin.io.vod_release import (
    VOD_IMAGE_SHAPE,
    check_point_count,
    point_file_size,
    points_from_bytes,
    read_image_shape,
    sensor_num_features,
)

#: Typographic characters mapped to their ASCII form before tokenizing.
_ASCII_FORMS = {
    '\u2013': '-',
    '\u2014': '-',
    '\u2212': '-',
    '\u2018': "'",
    '\u2019': "'",
    '\u201c': '"',
    '\u201d': '"',
    '\u2026': '...',
    '\u00a0': ' ',
}

PointsInput = Union[str, os.PathLike, np.ndarray]


def normalize_prompt(prompt: str, index: int = 0) -> str:
    """Check and normalise one prompt (the documented fallback for non-ASCII text).

    Empty prompts are an error, and so are NUL and other control characters and text that is
    not valid Unicode (bytes that were not UTF-8, e.g. from a command line in another
    encoding). Byte-order marks are removed. Unicode is NFKC-normalised and typographic dashes,
    quotes and spaces become ASCII; accents are dropped when the character has an ASCII base
    letter. Anything else that is not ASCII is kept (the tokenizer may read it as unknown)
    with a warning naming the characters.

    Raises:
        ValueError: if the prompt is not a string, is empty, holds a control character or is
            not valid Unicode.
    """
    if not isinstance(prompt, str):
        raise ValueError(f'prompt #{index} is {type(prompt).__name__}, not a string')
    _check_prompt_characters(prompt, index)
    text = ' '.join(unicodedata.normalize('NFKC', prompt.replace('\ufeff', ' ')).split())
    if not text:
        raise ValueError(f'prompt #{index} is empty')
    text = ''.join(_ASCII_FORMS.get(c, c) for c in text)
    if not text.isascii():
        stripped = ''.join(
            c for c in unicodedata.normalize('NFKD', text) if not unicodedata.combining(c)
        )
        others = sorted({c for c in stripped if not c.isascii()})
        if others:
            warnings.warn(
                f'prompt #{index} {prompt!r} has non-ASCII characters {others}; the '
                'English text encoder may read them as unknown tokens',
                stacklevel=2,
            )
        text = stripped
    return text


def _check_prompt_characters(prompt: str, index: int) -> None:
    try:
        prompt.encode('utf-8')
    except UnicodeEncodeError as err:  # lone surrogates: undecodable bytes (surrogateescape)
        raw = prompt[err.start : err.end].encode('utf-8', 'surrogateescape')
        raise ValueError(
            f'prompt #{index} is not valid UTF-8 text (byte 0x{raw[0]:02x} at character '
            f'{err.start + 1}); give prompts as UTF-8'
        ) from None
    for pos, char in enumerate(prompt):
        if unicodedata.category(char) == 'Cc' and not char.isspace():
            raise ValueError(
                f'prompt #{index} holds the control character U+{ord(char):04X} at character '
                f'{pos + 1}'
            )


#: Prompts run through the model together by default (``t2r infer --prompt-batch``): memory
#: grows with the batch, so it stays bounded however many prompts are given (issue 24: one
#: batch of 10,000 prompts took 22.8 GB).
DEFAULT_PROMPT_BATCH = 16


def check_prompt_batch(value) -> int:
    """A prompt batch size: a positive integer, else a ValueError naming the option."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f'--prompt-batch must be a positive integer, got {value!r}')
    return value


def check_score_thr(score_thr) -> float:
    """A score threshold: a finite number in [0, 1] (scores are probabilities).

    Raises:
        ValueError: NaN, inf, a value outside [0, 1] or not a number.
    """
    try:
        value = float(score_thr)
    except (TypeError, ValueError):
        raise ValueError(f'score threshold must be a number in [0, 1], got {score_thr!r}') from None
    if isinstance(score_thr, bool) or not math.isfinite(value) or not 0.0 <= value <= 1.0:
        raise ValueError(f'score threshold must be a number in [0, 1], got {score_thr!r}')
    return value


def resolve_device(device: Union[str, torch.device]) -> torch.device:
    """A torch device that exists on this machine.

    Raises:
        ValueError: Not a device name (``'gpu7'``), or a device this machine lacks
            (``'cuda:0'`` without CUDA, ``'cuda:3'`` with one GPU).
    """
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(
            f"device {device!r} is not a torch device name (e.g. 'cpu', 'cuda', 'cuda:0')"
        ) from None
    if dev.type == 'cpu':
        return dev
    backend = getattr(torch, dev.type, None)
    available = getattr(backend, 'is_available', None)
    if available is None or not available():
        raise ValueError(f'device {device!r}: {dev.type} is not available on this machine')
    count = getattr(backend, 'device_count', lambda: 1)()
    if dev.index is not None and dev.index >= count:
        raise ValueError(f'device {device!r}: this machine has {count} {dev.type} device(s)')
    return dev


def load_config(model: Union[str, os.PathLike, Config]) -> Config:
    """A model config, with one-line errors naming the file.

    Raises:
        InvalidInputError: Missing file, a file that is not a config (e.g. a ``.pth``), a
            syntax or other error while executing it.
    """
    if isinstance(model, Config):
        return model
    path = str(model)
    if not os.path.isfile(path):
        raise InvalidInputError(f'{path}: config file not found')
    if os.path.splitext(path)[1].lower() not in ('.py', '.json', '.yaml', '.yml'):
        raise InvalidInputError(
            f'{path}: not a config file (a .py config; checkpoints go in the second argument)'
        )
    try:
        return Config.fromfile(path)
    except SyntaxError as err:
        raise InvalidInputError(
            f'{path}: syntax error in the config ({err.msg}, line {err.lineno})'
        ) from None
    except Exception as err:  # the config's own code may raise anything
        first = next((x.strip() for x in str(err).splitlines() if x.strip()), '')
        raise InvalidInputError(
            f'{path}: cannot load the config ({type(err).__name__}: {first})'
        ) from None


def read_points_for(cfg: Config, points: PointsInput) -> np.ndarray:
    """A point file or array checked against a model config; no model is needed.

    The width is the config sensor's (7 radar, 4 LiDAR); besides size, emptiness and NaN
    checks the points must read as that sensor's
    (:func:`~t2r_plugin.datasets.point_checks.check_point_layout`, with the column names of the
    config's ``LoadTalk2RadarPoints``, unless it sets ``check_layout=False``).

    Returns:
        (N, F) float32 points with all file columns.

    Raises:
        InvalidInputError: Naming the file (or ``<points array>``) and the problem.
    """
    try:
        loader = dict(cfg.test_dataloader.dataset.pipeline[0])
    except (AttributeError, IndexError, KeyError, TypeError):
        loader = {}
    return read_sensor_points(
        points,
        cfg.get('sensor', 'radar_5frames'),
        loader.get('feature_names'),
        loader.get('check_layout', True),
    )


def read_sensor_points(
    points: PointsInput,
    sensor: str,
    feature_names: Optional[Sequence[str]] = None,
    check_layout: bool = True,
    allow_empty: bool = False,
) -> np.ndarray:
    """A point file or array of one sensor folder, checked as the point loader checks it.

    Args:
        points: A ``.bin`` file or an (N, F) array.
        sensor: Its sensor folder (its width: 7 radar, 4 LiDAR).
        feature_names: The file's column names (None: the defaults of the width).
        check_layout: Check that the points read as that sensor's
            (:func:`~t2r_plugin.datasets.point_checks.check_point_layout`).
        allow_empty: Accept a cloud without points.

    Returns:
        (N, F) float32 points with all file columns.

    Raises:
        InvalidInputError: Naming the file (or ``<points array>``) and the problem.
    """
    width = sensor_num_features(sensor)
    if isinstance(points, (str, os.PathLike)):
        source = str(points)
        point_file_size(source, width)  # the converter's check, before anything is read
        with open(source, 'rb') as f:
            buf = f.read()
    else:
        source = '<points array>'
        try:
            arr = np.asarray(points, dtype=np.float32)
        except (TypeError, ValueError) as err:
            raise InvalidInputError(f'{source}: not a numeric array ({err})') from None
        if arr.ndim != 2 or arr.shape[1] != width:
            raise InvalidInputError(
                f'{source}: shape {arr.shape}, expected (N, {width}) for sensor {sensor!r}'
            )
        check_point_count(len(arr), source)
        buf = np.ascontiguousarray(arr).tobytes()
    cloud = points_from_bytes(buf, width, source, allow_empty=allow_empty)[0]
    if check_layout:
        names = feature_names or _default_names(width)
        check_point_layout(cloud, list(names), source)
    return cloud


def check_calib(calib: Union[str, os.PathLike, dict]) -> dict:
    """A frame's calibration (``read_calib``'s dict) from a KITTI calib file or such a dict.

    Raises:
        InvalidInputError: A file that does not read (naming it).
        ValueError: A dict without the keys or with matrices that are not finite / invertible.
    """
    if isinstance(calib, (str, os.PathLike)):
        return read_calib(str(calib))
    return _check_calib_dict(calib)


#: Test-pipeline transforms that read the frame's calibration and image size (``images``).
CALIBRATED_TRANSFORMS = ('CameraFOVFilter',)


def needs_calibration(cfg: Config) -> List[str]:
    """The transforms of a config's test pipeline that need the frame's calibration.

    Returns:
        Their type names (empty: the points alone are enough).
    """
    try:
        pipeline = cfg.test_dataloader.dataset.pipeline
    except (AttributeError, KeyError, TypeError):
        return []
    return [t['type'] for t in _flat_transforms(pipeline) if t.get('type') in CALIBRATED_TRANSFORMS]


def _flat_transforms(pipeline: Sequence[dict]) -> List[dict]:
    """The transform configs of a pipeline, those wrapped by ``MultiSensorAugment`` included."""
    flat = []
    for t in pipeline:
        flat.append(t)
        if t.get('type') == 'MultiSensorAugment':
            flat += _flat_transforms(t.get('transforms') or [])
    return flat


def takes_prompts(cfg: Config) -> bool:
    """Whether a config's detector answers prompts, read from its class (no model is built).

    False for a text-blind detector such as mmdet3d's PointPillars of configs/vod/.
    """
    from mmdet3d.registry import MODELS as registry

    model_type = cfg.get('model', {}).get('type')
    with registry.switch_scope_and_registry(cfg.get('default_scope', 'mmdet3d')) as models:
        cls = models.get(model_type) if isinstance(model_type, str) else model_type
    if not isinstance(cls, type):
        # an unknown type (the build says so) or a builder function such as
        # TextConditioned3DDetector's, whose product is known once built: a prompt is asked for
        return True
    return hasattr(cls, 'predict_prompts')


def image_shape_of(image: Union[str, os.PathLike, np.ndarray, None]) -> Tuple[int, int]:
    """(height, width) of the frame's camera image (px).

    That of ``image`` (a file, read from its header, or an (H, W, 3) array), else VoD's image
    size, 1216 x 1936.
    """
    if image is None:
        return VOD_IMAGE_SHAPE
    if isinstance(image, (str, os.PathLike)):
        return read_image_shape(str(image))
    return tuple(int(v) for v in np.shape(image)[:2])


class Talk2RadarInferencer:
    """Answer prompts on single frames with a trained Talk2Radar model.

    Args:
        model: Config file path or loaded :class:`Config` of the model (its
            ``test_dataloader.dataset.pipeline`` gives the point preprocessing).
        weights: Checkpoint file (``.pth``). None initialises the weights (``init_weights``):
            useful for tests and timing only.
        device: Torch device, e.g. ``'cpu'`` or ``'cuda:0'`` (checked to exist).
        allow_partial: Load a checkpoint that does not fit the model (missing, unexpected or
            reshaped tensors) as far as it fits, with a warning; by default that is an error
            (see :mod:`t2r_plugin.apis.checkpoint`).
        prompt_batch: How many prompts run through the model together
            (:data:`DEFAULT_PROMPT_BATCH`); the results are the same for any value, memory
            grows with it, not with the number of prompts.

    Example:
        >>> inferencer = Talk2RadarInferencer('t_radarnet.py', 'epoch_80.pth')
        >>> results = inferencer('00042.bin', ['the car on the left', 'the cyclist ahead'])
        >>> results[0]['bboxes_3d']   # (N, 7) x, y, z, l, w, h, yaw in the sensor frame
        >>> fused = Talk2RadarInferencer('t-radarnet_..._text-routed_...-lidar-radar5.py', 'x.pth')
        >>> fused({'radar_5frames': 'R.bin', 'lidar': 'L.bin'}, 'the car moving away',
        ...       calib={'radar_5frames': 'Rc.txt', 'lidar': 'Lc.txt'})[0]['sensors_used']
        ['radar_5frames', 'lidar']
    """

    def __init__(
        self,
        model: Union[str, Config],
        weights: Optional[str] = None,
        device: str = 'cpu',
        allow_partial: bool = False,
        prompt_batch: Optional[int] = None,
    ) -> None:
        self.prompt_batch = check_prompt_batch(
            DEFAULT_PROMPT_BATCH if prompt_batch is None else prompt_batch
        )
        cfg = load_config(model)
        source = cfg.filename or '<config>'
        self.device = resolve_device(device)
        if weights is not None and not os.path.isfile(weights):
            raise FileNotFoundError(f'checkpoint not found: {weights}')
        # Read (and check) the checkpoint before the slow model build.
        state = read_state_dict(weights) if weights is not None else None
        init_default_scope(cfg.get('default_scope', 'mmdet3d'))
        self.cfg = cfg
        if 'model' not in cfg:
            raise InvalidInputError(f'{source}: the config has no model')
        try:
            self.model = MODELS.build(cfg.model)
        except Exception as err:  # unknown types, bad arguments: the registry says which
            first = next((x.strip() for x in str(err).splitlines() if x.strip()), '')
            raise InvalidInputError(
                f'{source}: cannot build its model ({type(err).__name__}: {first.strip(chr(34))})'
            ) from None
        if weights is not None:
            self.load_report = load_weights(
                self.model, weights, allow_partial=allow_partial, state=state
            )
        else:
            self.model.init_weights()
            self.load_report = None
        self.model.to(self.device).eval()

        try:
            dataset = cfg.test_dataloader.dataset
            pipeline = [dict(t) for t in dataset.pipeline]
        except (AttributeError, KeyError, TypeError):
            raise InvalidInputError(
                f'{source}: the config has no test_dataloader.dataset.pipeline'
            ) from None
        self.class_names = tuple(
            dataset.get('metainfo', {}).get('classes') or cfg.get('class_names', ())
        )
        first = pipeline[0].get('type') if pipeline else None
        if first not in ('LoadTalk2RadarPoints', 'LoadMultiSensorPoints'):
            raise ValueError(
                f'{source}: the test pipeline must start with LoadTalk2RadarPoints or '
                f'LoadMultiSensorPoints, got {first}'
            )
        self.loader = Compose(pipeline[:1]).transforms[0]
        self.pipeline = Compose(pipeline[1:])
        self.needs_calibration = needs_calibration(cfg)
        #: Whether the model answers prompts (False: a text-blind detector, prompts optional).
        self.takes_prompts = hasattr(self.model, 'predict_prompts')
        #: The sensors of a multi-sensor config (None: one sensor, ``cfg.sensor``).
        self.sensor_spec = multi_sensor_spec(cfg)
        if self.sensor_spec is None:
            self.file_features = sensor_num_features(cfg.get('sensor', 'radar_5frames'))
        text_encoder = getattr(self.model, 'text_encoder', None)
        self.max_tokens = getattr(text_encoder, 'max_length', None)
        self._tokenizer = getattr(getattr(text_encoder, 'tokenizer', None), 'tokenizer', None)

    # ------------------------------------------------------------------ inputs
    def load_points(self, points: PointsInput) -> np.ndarray:
        """Read and validate a point file or array: (N, F) float32 with all file columns.

        See :func:`read_points_for`: size, emptiness, NaN, and that the points read as the
        config sensor's.
        """
        return read_points_for(self.cfg, points)

    def check_prompts(self, prompts: Union[str, Sequence[str], None]) -> List[Optional[str]]:
        """Normalise prompts; warn about those the text encoder truncates.

        A text-blind detector may be given none: ``[None]``, one answer without a prompt.
        """
        prompts = [] if prompts is None else [prompts] if isinstance(prompts, str) else prompts
        prompts = list(prompts)
        if not prompts:
            if not self.takes_prompts:
                return [None]
            raise ValueError('no prompt given (this model answers prompts)')
        prompts = [normalize_prompt(p, i) for i, p in enumerate(prompts)]
        if self._tokenizer is not None and self.max_tokens:
            for i, p in enumerate(prompts):
                n = len(self._tokenizer(p, truncation=False)['input_ids'])
                if n > self.max_tokens:
                    warnings.warn(
                        f'prompt #{i} has {n} tokens; the text encoder reads only '
                        f'the first {self.max_tokens} (the rest is truncated)',
                        stacklevel=2,
                    )
        return prompts

    def _frame_data(
        self, points: np.ndarray, calib: Optional[dict], image_shape: Tuple[int, int]
    ) -> dict:
        cols, names = self.loader._columns(
            list(self.loader.feature_names or _default_names(points.shape[1])), '<points>'
        )
        kept = np.ascontiguousarray(points[:, cols])
        results = dict(
            points=get_points_type('LIDAR')(kept, points_dim=kept.shape[1]),
            point_feature_names=names,
            num_pts_feats=points.shape[1],
            **self._sample_fields(),
        )
        return self._run_pipeline(results, calib, image_shape)

    @staticmethod
    def _sample_fields() -> dict:
        return dict(
            sample_idx=0,
            frame_id='',
            prompt='',
            box_type_3d=LiDARInstance3DBoxes,
            box_mode_3d=Box3DMode.LIDAR,
        )

    def _sensor_frame_data(self, frame: SensorFrame, image_shape: Tuple[int, int]) -> dict:
        """The model input of a multi-sensor frame, through the config's own loader.

        Each given cloud (already in the frame sensor's frame) keeps the loader's columns;
        an absent sensor is the empty cloud the loader gives it (``allow_missing``).
        """
        spec = self.sensor_spec
        clouds = {}
        for name, folder in spec.folders.items():
            loader = self.loader.loaders[name]
            cloud = frame.clouds.get(folder)
            if cloud is None:
                names = list(loader.use_features)
                clouds[name] = (np.zeros((0, len(names)), dtype=np.float32), names)
                continue
            file_names = spec.feature_names.get(folder) or _default_names(cloud.shape[1])
            cols, kept = loader._columns(list(file_names), folder)
            clouds[name] = (np.ascontiguousarray(cloud[:, cols]), kept)
        results = self.loader.add_clouds(self._sample_fields(), clouds)
        return self._run_pipeline(results, frame.matrices, image_shape)

    def _run_pipeline(
        self, results: dict, calib: Optional[dict], image_shape: Tuple[int, int]
    ) -> dict:
        if calib is not None:
            # what a dataset sample holds (VoDDataset.parse_data_info): the matrices, and per
            # camera of the pipeline the matrices and the image size
            matrices = {k: v.tolist() for k, v in calib.items()}
            results.update(matrices)
            height, width = image_shape
            cams = {t.cam for t in _transforms_of(self.pipeline) if hasattr(t, 'cam')} | {'CAM2'}
            results['images'] = {
                cam: dict(matrices, img_path=None, height=height, width=width)
                for cam in sorted(cams)
            }
        packed = self.pipeline(results)
        inputs = {k: [v.to(self.device)] for k, v in packed['inputs'].items()}
        return dict(inputs=inputs, data_samples=[packed['data_samples']])

    def read_frame(
        self,
        points: Union[PointsInput, Mapping[str, PointsInput]],
        calib: Union[str, dict, Mapping, None] = None,
    ) -> SensorFrame:
        """The clouds of a frame as the model sees them, with the calibration of their frame.

        Args:
            points: A single-sensor model's point file or array, or a multi-sensor model's
                ``{sensor: file or array}``.
            calib: The frame's calibration (single sensor), or ``{sensor: calibration}``.

        Returns:
            A :class:`~t2r_plugin.apis.multi_sensor_inputs.SensorFrame` (one cloud, keyed by
            the config's ``sensor``, for a single-sensor model).
        """
        if self.sensor_spec is not None:
            return read_sensor_frame(self.sensor_spec, points, calib, bool(self.needs_calibration))
        if isinstance(points, Mapping):
            raise InvalidInputError(
                f'{self.cfg.filename or "the config"} reads one sensor '
                f'({self.cfg.get("sensor", "radar_5frames")}): give its points as a file or an '
                'array, not a dict of sensors'
            )
        sensor = self.cfg.get('sensor', 'radar_5frames')
        return SensorFrame(
            {sensor: self.load_points(points)},
            {sensor: np.eye(4)},
            self._calib_matrices(calib),
            [],
            multi_sensor=False,
        )

    def _sensors_used(self, sample: Det3DDataSample, data: dict) -> List[str]:
        """The sensor folders whose points the model used for one answer.

        A multi-branch model records them (``metainfo['sensors_used']``, its sensor names);
        an early-fusion model's are the sensors flagged in its input cloud (the loader's last
        columns, ``is_<sensor>``), i.e. those with a point left after the range filter.
        """
        spec = self.sensor_spec
        used = sample.metainfo.get('sensors_used')
        if used is not None:
            return [spec.folders.get(name, name) for name in used]
        cloud = data['inputs']['points'][0]
        if spec.early_fusion:
            flags = cloud[:, cloud.shape[1] - len(spec.folders) :] > 0.5
            present = flags.any(0).tolist()
            return [folder for folder, ok in zip(spec.sensors, present) if ok]
        return [  # a model that does not record them: the sensors with a point in range
            spec.folders[name]
            for name in spec.folders
            if len(data['inputs'].get(self.loader_key(name), [cloud[:0]])[0])
        ]

    def loader_key(self, name: str) -> str:
        """The input key of a model sensor's cloud (``points`` or ``points_<name>``)."""
        return 'points' if name == self.loader.points_sensor else f'points_{name}'

    # ------------------------------------------------------------------ call
    @torch.no_grad()
    def __call__(
        self,
        points: Union[PointsInput, Mapping[str, PointsInput]],
        prompts: Union[str, Sequence[str], None] = None,
        calib: Union[str, dict, Mapping, None] = None,
        score_thr: float = 0.0,
        return_datasamples: bool = False,
        image: Union[str, os.PathLike, np.ndarray, None] = None,
    ) -> List[Dict]:
        """Detect the objects each prompt refers to.

        Args:
            points: A point ``.bin`` file of the config's sensor, or an (N, F) array. For a
                multi-sensor config (:attr:`sensor_spec`), ``{sensor: file or array}`` keyed
                by sensor folder (``radar_5frames``, ``lidar``) or the model's sensor name;
                a sensor the test pipeline allows to be missing may be left out
                (:mod:`~t2r_plugin.apis.multi_sensor_inputs`).
            prompts: One prompt or a list of K prompts; None for a text-blind detector
                (:attr:`takes_prompts` False): one result, ``prompt`` None.
            calib: KITTI calibration file (or the dict of ``read_calib``) of the frame; when
                given, results also hold KITTI camera-frame label lines. Needed by a test
                pipeline with ``CameraFOVFilter`` (the VoD configs): it reaches every
                transform as a dataset sample holds it (``images.CAM2``). For a multi-sensor
                config, ``{sensor: calibration}``: every given sensor's own, and the frame
                sensor's whenever another sensor is given.
            score_thr: Boxes below this score are dropped.
            return_datasamples: Also return the raw ``Det3DDataSample`` of each prompt.
            image: The frame's camera image (file or (H, W, 3) array): only its size (px) is
                used, for the camera field of view and the image boxes of ``kitti_lines``;
                without it, VoD's image size (1216 x 1936).

        Returns:
            One dict per prompt: ``prompt``, ``bboxes_3d`` ((N, 7) sensor frame, the frame
            sensor's for a multi-sensor config: x, y, z of the bottom centre, l, w, h in m,
            yaw in rad), ``scores_3d`` (N,), ``labels_3d`` (N,), ``label_names`` (N,), with
            ``calib`` ``kitti_lines`` (camera frame), and for a multi-sensor config
            ``sensors_used``: the sensor folders whose points the answer used.

        Raises:
            ValueError: No prompt for a model that answers prompts; no ``calib`` for a
                pipeline that needs it.
            InvalidInputError: Points or calibrations that do not fit the config (naming the
                sensor or the file).
        """
        score_thr = check_score_thr(score_thr)
        prompts = self.check_prompts(prompts)
        multi = self.sensor_spec is not None
        if not multi and calib is None and self.needs_calibration:
            raise ValueError(
                f'the test pipeline of {self.cfg.filename or "the config"} has '
                f"{', '.join(self.needs_calibration)}, which needs the frame's calibration: "
                'give calib (t2r infer --calib FILE)'
            )
        shape = image_shape_of(image)
        frame = self.read_frame(points, calib)
        matrices = frame.matrices
        if multi:
            data = self._sensor_frame_data(frame, shape)
            self._warn_missing(frame)
        else:
            data = self._frame_data(next(iter(frame.clouds.values())), matrices, shape)
        clouds = [v[0] for k, v in data['inputs'].items() if k.startswith('points')]
        if sum(len(c) for c in clouds) == 0:
            total = sum(len(c) for c in frame.clouds.values())
            if multi:
                name = ', '.join(frame.clouds)
            else:
                name = points if isinstance(points, (str, os.PathLike)) else '<points array>'
            warnings.warn(
                f"{name}: none of its {total} points lies in the model's point range; "
                f'no boxes for any prompt',
                stacklevel=2,
            )
            empty = [self._empty_result(p, matrices, return_datasamples) for p in prompts]
            if multi:
                empty = [dict(r, sensors_used=[]) for r in empty]
            return empty
        if self.takes_prompts:
            samples = []  # in chunks: memory stays bounded, each prompt's answer is the same
            for start in range(0, len(prompts), self.prompt_batch):
                chunk = prompts[start : start + self.prompt_batch]
                samples += self.model.predict_prompts(copy.deepcopy(data), chunk)
        else:  # a text-blind detector: the same answer for every prompt
            sample = self.model.test_step(data)[0]
            samples = []
            for p in prompts:
                s = sample.clone()
                s.set_metainfo(dict(prompt=p or ''))
                samples.append(s)
        results = [
            self._result(s, p, score_thr, matrices, return_datasamples, shape)
            for s, p in zip(samples, prompts)
        ]
        if multi:
            for res, sample in zip(results, samples):
                res['sensors_used'] = self._sensors_used(sample, data)
        return results

    def _warn_missing(self, frame: SensorFrame) -> None:
        """Warn about the sensors left out (a model trained without sensor dropout)."""
        if not frame.missing:
            return
        dropout = self.cfg.model.get('sensor_dropout', 0.0)
        if isinstance(dropout, Mapping):
            trained = any(float(v) > 0 for v in dropout.values())
        else:
            trained = float(dropout or 0.0) > 0
        note = (
            'it was trained with sensor dropout'
            if trained
            else 'it was not trained with sensor dropout, so expect worse answers'
        )
        warnings.warn(
            f'no points of {", ".join(frame.missing)}: the model answers with '
            f'{", ".join(frame.clouds)} alone ({note})',
            stacklevel=3,
        )

    def _result(
        self,
        sample: Det3DDataSample,
        prompt: str,
        score_thr: float,
        matrices: Optional[dict],
        return_datasample: bool,
        image_shape: Tuple[int, int] = VOD_IMAGE_SHAPE,
    ) -> Dict:
        pred = sample.pred_instances_3d
        keep = pred.scores_3d >= score_thr
        boxes = pred.bboxes_3d[keep.to(pred.bboxes_3d.tensor.device)]
        scores = pred.scores_3d[keep].cpu().numpy()
        labels = pred.labels_3d[keep].cpu().numpy()
        out = dict(
            prompt=prompt,
            bboxes_3d=boxes.tensor[:, :7].cpu().numpy().tolist(),
            scores_3d=scores.tolist(),
            labels_3d=labels.tolist(),
            label_names=[self._name(i) for i in labels],
        )
        if matrices is not None:
            from t2r_plugin.evaluation.functional.annotations import (
                annotation_lines,
                predictions_to_annotation,
            )

            anno = predictions_to_annotation(
                boxes,
                scores,
                labels,
                self.class_names,
                matrices['lidar2cam'],
                matrices['cam2img'],
                image_shape,
            )
            out['kitti_lines'] = annotation_lines(anno)
        if return_datasample:
            out['data_sample'] = sample
        return out

    def _empty_result(self, prompt: str, matrices: Optional[dict], return_datasample: bool) -> Dict:
        out = dict(prompt=prompt, bboxes_3d=[], scores_3d=[], labels_3d=[], label_names=[])
        if matrices is not None:
            out['kitti_lines'] = []
        if return_datasample:
            out['data_sample'] = None
        return out

    # ------------------------------------------------------------------ pictures
    def _calib_matrices(self, calib: Union[str, dict, None]) -> Optional[dict]:
        if calib is None:
            return None
        raw = read_calib(str(calib)) if isinstance(calib, (str, os.PathLike)) else calib
        return calib_to_matrices(_check_calib_dict(raw))

    def visualize(
        self,
        points: Union[PointsInput, Mapping[str, PointsInput]],
        results: Sequence[Dict],
        out_files: Optional[Sequence[str]] = None,
        image: Union[str, os.PathLike, np.ndarray, None] = None,
        calib: Union[str, dict, Mapping, None] = None,
        label_top_k: int = 5,
        objects: Optional[Dict] = None,
    ) -> List[np.ndarray]:
        """Pictures of the results: the camera view beside the BEV, one per prompt.

        Args:
            points: The frame's point file or (N, F) array (as given to the call), or a
                multi-sensor config's ``{sensor: file or array}``: radar points are coloured
                by their compensated radial velocity, LiDAR points drawn small in grey.
            results: What the call returned (one dict per prompt); a result may add
                ``gt_bboxes_3d`` / ``gt_labels_3d``: its ground truth (a prompt's referents).
            out_files: One PNG path per result (written atomically), or None.
            image: The frame's ``image_2`` (file or (H, W, 3) uint8 RGB); without it the
                pictures are the BEV alone.
            calib: The frame's KITTI calibration (file or ``read_calib`` dict), needed with
                ``image``; for a multi-sensor config ``{sensor: calibration}`` as in the call.
            label_top_k: Texts for the best ``label_top_k`` boxes of each prompt.
            objects: Other objects of the frame, drawn apart from the ground truth in every
                picture (grey, dotted): ``bboxes_3d`` (J, 7) and ``labels_3d`` (J,), e.g. a
                label file's objects, of which the prompts' referents are not known.

        Returns:
            The (H, W, 3) uint8 RGB pictures.
        """
        from t2r_plugin.visualization import Scene, render_scene

        if image is not None and calib is None:
            raise ValueError('a camera picture needs the calibration of the frame (calib)')
        if out_files is not None and len(out_files) != len(results):
            raise ValueError(f'{len(out_files)} picture files for {len(results)} results')
        frame = self.read_frame(points, calib if self.sensor_spec or image is not None else None)
        radar, lidar = picture_clouds(frame)
        matrices = frame.matrices if image is not None else None
        if image is not None and matrices is None:
            raise ValueError(
                'a camera picture needs the calibration of the frame sensor '
                f'{self.sensor_spec.frame_sensor!r}'
            )
        objects = objects or {}
        pictures = []
        for k, res in enumerate(results):
            scene = Scene(
                radar,
                res['prompt'],
                gt_boxes=res.get('gt_bboxes_3d'),
                gt_labels=res.get('gt_labels_3d'),
                pred_boxes=res['bboxes_3d'],
                pred_scores=res['scores_3d'],
                pred_labels=res['labels_3d'],
                other_boxes=objects.get('bboxes_3d'),
                other_labels=objects.get('labels_3d'),
                class_names=self.class_names,
                image=image,
                lidar2cam=None if matrices is None else matrices['lidar2cam'],
                cam2img=None if matrices is None else matrices['cam2img'],
                lidar_points=lidar,
            )
            out_file = None if out_files is None else out_files[k]
            pictures.append(render_scene(scene, label_top_k=label_top_k, out_file=out_file))
        return pictures

    def to_html(
        self,
        points: Union[PointsInput, Mapping[str, PointsInput]],
        results: Sequence[Dict],
        out_file: str,
        title: str = '',
        objects: Optional[Dict] = None,
        calib: Optional[Mapping] = None,
    ) -> str:
        """Write the interactive 3D page of the results (one self-contained HTML file).

        Every prompt's boxes are a layer of their own (its referents too, when a result has
        ``gt_bboxes_3d``), and ``objects`` (as in :meth:`visualize`) one layer of the frame;
        see :func:`t2r_plugin.visualization.write_html`. A multi-sensor config takes
        ``points`` and ``calib`` as the call does; its LiDAR points are a grey layer of their
        own. Returns ``out_file``.
        """
        from t2r_plugin.visualization import write_html

        frame = self.read_frame(points, calib if self.sensor_spec is not None else None)
        radar, lidar = picture_clouds(frame)
        return write_html(
            out_file,
            radar,
            results,
            class_names=self.class_names,
            title=title,
            objects=objects,
            lidar_points=lidar,
        )

    def _name(self, label: int) -> str:
        label = int(label)
        return self.class_names[label] if 0 <= label < len(self.class_names) else str(label)


def _check_calib_dict(calib) -> dict:
    """A calibration dict (``read_calib``'s form): the keys present, each a finite matrix."""
    if not isinstance(calib, dict):
        raise ValueError(f'calib must be a file or a dict of matrices, got {type(calib).__name__}')
    shapes = dict(P2=(3, 4), R0_rect=(3, 3), Tr_velo_to_cam=(3, 4))
    for key in REQUIRED_CALIB_KEYS:
        if key not in calib:
            raise ValueError(f'calibration dict lacks the key {key!r}')
        try:
            value = np.asarray(calib[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f'calibration {key!r} is not a numeric matrix') from None
        want = shapes.get(key)
        if want is not None and value.size == want[0] * want[1]:
            value = value.reshape(want)
        if want is not None and value.shape != want:
            raise ValueError(f'calibration {key!r} has shape {value.shape}, expected {want}')
        if not np.isfinite(value).all():
            raise ValueError(f'calibration {key!r} holds NaN or inf')
        sv = np.linalg.svd(value[:, :3], compute_uv=False)
        if sv[0] == 0 or sv[-1] < SINGULAR_RATIO * sv[0]:
            raise ValueError(f'calibration {key!r} is singular (its left 3x3 has no inverse)')
        calib = {**calib, key: value}
    return calib


def picture_clouds(frame: SensorFrame) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """The clouds a picture draws: ``(points, lidar_points)`` of a frame.

    A single-sensor frame's cloud is ``points`` whatever its sensor (coloured as it always
    was: radar by velocity, LiDAR by height) and ``lidar_points`` is None. A multi-sensor
    frame's radar clouds (7 columns) are ``points`` ((0, 7) when none was given) and its
    LiDAR clouds ``lidar_points`` (None when none was given).
    """
    from t2r_plugin.io.vod_release import LIDAR_FEATURES, RADAR_FEATURES

    clouds = list(frame.clouds.values())
    if not frame.multi_sensor:
        return clouds[0], None
    radar = [c for c in clouds if c.shape[1] == len(RADAR_FEATURES)]
    lidar = [c for c in clouds if c.shape[1] == len(LIDAR_FEATURES)]
    points = np.concatenate(radar) if radar else np.zeros((0, len(RADAR_FEATURES)), np.float32)
    return points, (np.concatenate(lidar) if lidar else None)


def _transforms_of(pipeline) -> list:
    """The transforms of a ``Compose``, those a ``MultiSensorAugment`` wraps included."""
    flat = []
    for t in pipeline.transforms:
        flat.append(t)
        inner = getattr(t, 'transforms', None)
        if inner is not None and hasattr(inner, 'transforms'):
            flat += _transforms_of(inner)
    return flat


def _default_names(num_features: int) -> Sequence[str]:
    from t2r_plugin.io.vod_release import default_feature_names

    return default_feature_names(num_features)
