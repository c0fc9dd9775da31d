"""Talk2Radar / VoD release (+ optional JSONL manifest) -> mmdet3d v2-style info files.

The output follows ``docs/info_format.md``: ``<out>/talk2radar_infos_<split>.pkl`` holding
``dict(metainfo=..., data_list=[...])``, one entry per (frame, prompt, referred objects)
sample, with paths relative to the dataset root.

The input is one sensor folder of the release (:mod:`t2r_plugin.io.vod_release`): split files
in ``<sensor>/ImageSets/`` (or the root's ``ImageSets/``), train and val frames under
``<sensor>/training/``, test frames under ``<sensor>/testing/`` (no labels: their infos carry
the prompts and no instances). Two sources of prompts:

- **release layout** (one prompt per frame): ``prompt/<id>.txt`` with ``label_2/<id>.txt``;
- **JSONL manifest** (several prompts per frame): one JSON object per line,
  ``{"frame": "00042", "prompt": "...", "objects": [...], "tags": [...]}`` where ``objects``
  are KITTI label lines (strings) or indices into the lines of ``label_2/<id>.txt``, and
  ``tags`` (optional) is a subset of motion / depth / velocity (inferred from the text when
  absent). A frame's prompts get ``prompt_id`` ``<frame>_0``, ``<frame>_1``, ... in manifest
  order.

Bad input raises :class:`InvalidInputError` naming the file and the problem (operating-system
errors too, as one line naming the path). Documented, counted fallbacks instead (logged, and
listed by :func:`convert_split`):

- a split whose file is absent, or that converts to no sample: not written, logged as missing
  (no split converted at all is an error);
- a frame id listed in a split whose files are all absent (``missing_frames='skip'``, the
  default; ``'error'`` makes it fatal). A frame that has some of its files but lacks another
  (e.g. a calibration) is always an error;
- a frame listed twice in one split file, an identical manifest line repeated: one sample,
  a counted warning. A frame in two splits and a manifest prompt repeated with other objects
  or tags are errors (split leakage, conflicting annotations).

Every split is converted before anything is written; then all info files are written to
temporary files and renamed over the old ones, so a failed run leaves earlier outputs as they
were.

Without prompts (``with_prompts=False``, ``t2r create-data --no-prompts``) the release is read
as View-of-Delft has it: one sample per frame holding every ``label_2`` object (classes outside
the configured ones kept with label -1), no ``prompt/`` folder or manifest needed, written to
``<out>/vod_infos_<split>.pkl`` with ``metainfo.dataset == 'VoD'`` (read by ``VoDDataset`` and
``VoDMetric``).
"""

from __future__ import annotations

import json
import os
import os.path as osp
import sys
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

from t2r_plugin.datasets.prompt_tags import infer_prompt_tags, validate_tags
from t2r_plugin.errors import InvalidInputError
from t2r_plugin.io.kitti import (
    KittiObject,
    calib_to_matrices,
    parse_label_line,
    read_calib,
    read_label_file,
    read_label_lines,
    read_text_lines,
)
from t2r_plugin.io.outputs import atomic_write, describe_os_error, output_group, probe_writable
from t2r_plugin.io.safe_load import info_file_bytes
from t2r_plugin.io.vod_release import (
    SPLIT_PARTS,
    VOD_IMAGE_SHAPE,
    SensorFolder,
    check_class_name,
    check_points_file,
    clean_prompt,
    find_image,
    find_sensor_folder,
    read_image_shape,
    read_prompt,
    read_split,
    relpath,
    sensor_dirs,
    sensor_num_features,
)
from t2r_plugin.progress import track

DEFAULT_CLASSES: Tuple[str, ...] = ('Pedestrian', 'Cyclist', 'Car')
SPLITS: Tuple[str, ...] = ('train', 'val', 'test')
INFO_VERSION = '1.0'
#: The manifest looked for when none is given (in the sensor folder, then at the root).
MANIFEST_NAME = 'prompts.jsonl'


@dataclass
class ManifestEntry:
    """One manifest line.

    Attributes:
        frame: Frame id.
        prompt: Prompt text.
        objects: Label lines (str) or indices (int) into the frame's ``label_2`` lines.
        tags: Tags from the manifest, or None to infer them.
        source: ``path:line`` for error messages.
    """

    frame: str
    prompt: str
    objects: List[Union[str, int]]
    tags: Optional[List[str]]
    source: str


class Manifest(OrderedDict):
    """``{frame id: [ManifestEntry, ...]}`` in manifest order, as :func:`read_manifest` reads it.

    Attributes:
        path: The manifest file.
        repeated_lines: ``(line, first line)`` sources of the identical repeats that were
            dropped.
    """

    def __init__(self, path: str = '') -> None:
        super().__init__()
        self.path = path
        self.repeated_lines: List[Tuple[str, str]] = []


def read_manifest(path: str) -> Manifest:
    """Read a JSONL manifest, grouped by frame id (manifest order kept).

    A line repeating an earlier one exactly (same frame, prompt, objects and tags) is dropped
    and listed in ``repeated_lines``; the same frame and prompt with other objects or tags is an
    error naming both lines. Prompts go through :func:`~t2r_plugin.io.vod_release.clean_prompt`
    (byte-order marks dropped, NUL characters refused).
    """
    frames = Manifest(path)
    seen: Dict[Tuple[str, str], ManifestEntry] = {}
    for lineno, line in enumerate(read_text_lines(path, 'manifest'), 1):
        if not line.strip():
            continue
        source = f'{path}:{lineno}'
        try:
            item = json.loads(line)
        except json.JSONDecodeError as err:
            raise InvalidInputError(f'{source}: not valid JSON ({err.msg})') from None
        if not isinstance(item, dict):
            raise InvalidInputError(f'{source}: expected a JSON object')
        missing = [k for k in ('frame', 'prompt', 'objects') if k not in item]
        if missing:
            raise InvalidInputError(f'{source}: missing key(s) {", ".join(missing)}')
        frame = item['frame']
        if isinstance(frame, int) and not isinstance(frame, bool):
            frame = f'{frame:05d}'
        if not isinstance(frame, str) or not frame.strip():
            raise InvalidInputError(f'{source}: "frame" must be a frame id string')
        frame = frame.strip()
        prompt = item['prompt']
        if not isinstance(prompt, str):
            raise InvalidInputError(f'{source}: "prompt" must be a string')
        prompt = clean_prompt(prompt, source)
        objects = item['objects']
        if not isinstance(objects, list) or not all(
            isinstance(o, str) or (isinstance(o, int) and not isinstance(o, bool)) for o in objects
        ):
            raise InvalidInputError(
                f'{source}: "objects" must be a list of label lines or line indices'
            )
        tags = item.get('tags')
        if tags is not None:
            if not isinstance(tags, list):
                raise InvalidInputError(f'{source}: "tags" must be a list')
            tags = validate_tags(tags, source)
        entry = ManifestEntry(frame, prompt, objects, tags, source)
        first = seen.get((frame, prompt))
        if first is not None:
            if (first.objects, first.tags) != (objects, tags):
                raise InvalidInputError(
                    f'{source}: frame {frame} has this prompt already on {first.source} with '
                    f'other objects or tags (conflicting repeat)'
                )
            frames.repeated_lines.append((source, first.source))
            continue
        seen[(frame, prompt)] = entry
        frames.setdefault(frame, []).append(entry)
    return frames


def _instance(obj: KittiObject, classes: Sequence[str]) -> dict:
    label = classes.index(obj.name) if obj.name in classes else -1
    return dict(
        name=obj.name,
        bbox=[float(v) for v in obj.bbox],
        bbox_label=label,
        bbox_label_3d=label,
        bbox_3d=[float(v) for v in obj.bbox_3d],
        truncated=float(obj.truncated),
        occluded=int(obj.occluded),
        alpha=float(obj.alpha),
        score=0.0 if obj.score is None else float(obj.score),
    )


@dataclass
class SplitResult:
    """What :func:`convert_split` produced and skipped.

    Attributes:
        data_list: The info entries.
        skipped_frames: Frame ids listed in the split but absent from the folder.
        frames_without_prompts: Frame ids in the split that have no prompt (no manifest line;
            in ``testing/`` without a manifest: no ``prompt/<id>.txt``).
        ignored_instances: Instances whose class is outside the configured classes.
        repeated_frames: Frame ids listed more than once (converted once).
        unlabelled_objects: Manifest objects given for frames of the unlabelled ``testing/``
            part, not used (the test split carries no instances).
    """

    data_list: List[dict] = field(default_factory=list)
    skipped_frames: List[str] = field(default_factory=list)
    frames_without_prompts: List[str] = field(default_factory=list)
    ignored_instances: int = 0
    repeated_frames: List[str] = field(default_factory=list)
    unlabelled_objects: int = 0


def _frame_files(dirs: Dict[str, str], frame_id: str) -> Dict[str, str]:
    return dict(
        velodyne=osp.join(dirs['velodyne'], frame_id + '.bin'),
        calib=osp.join(dirs['calib'], frame_id + '.txt'),
        label=osp.join(dirs['label_2'], frame_id + '.txt'),
        prompt=osp.join(dirs['prompt'], frame_id + '.txt'),
    )


_WHAT = dict(velodyne='point', calib='calibration', label='label', prompt='prompt')


def unique_ids(frame_ids: Sequence[str]) -> Tuple[List[str], List[str]]:
    """``(ids in first-seen order without repeats, ids that were repeated)``."""
    seen: Dict[str, int] = OrderedDict()
    for frame_id in frame_ids:
        seen[frame_id] = seen.get(frame_id, 0) + 1
    return list(seen), [f for f, n in seen.items() if n > 1]


def convert_split(
    root: str,
    sensor: str,
    frame_ids: Sequence[str],
    manifest: Optional[Dict[str, List[ManifestEntry]]] = None,
    classes: Sequence[str] = DEFAULT_CLASSES,
    missing_frames: str = 'skip',
    unknown_classes: str = 'error',
    validate_points: bool = True,
    start_index: int = 0,
    part: str = 'training',
    folder: Optional[str] = None,
    with_prompts: bool = True,
) -> SplitResult:
    """Build the info entries of one split.

    Args:
        root: Dataset root (holds the sensor folder; info paths are relative to it).
        sensor: Point sensor (``radar``, ``radar_3_scans``, ``radar_5frames``,
            ``radar_5_scans``, ``lidar``): decides the point width.
        frame_ids: Frames of the split, in order; a repeated id is converted once (listed in
            ``repeated_frames``).
        manifest: Prompts per frame (see :func:`read_manifest`); None for the release layout.
        classes: Configured classes; other class strings get label -1.
        missing_frames: ``'skip'`` (count and skip frames whose files are all absent) or
            ``'error'``.
        unknown_classes: ``'error'`` for class strings outside the VoD/KITTI vocabulary, or
            ``'ignore'`` to keep them as label -1.
        validate_points: Decode every point file and reject empty / NaN / inf clouds (else
            only the file size is checked).
        start_index: First ``sample_idx``.
        part: ``'training'`` (labelled frames) or ``'testing'`` (the test split: no labels,
            so no instances; a prompt file is optional, frames without one are counted).
        folder: Name of the sensor folder under ``root`` when it differs from ``sensor``
            (``radar_5_scans`` holding ``radar_5frames`` points).
        with_prompts: False: one sample per frame holding every ``label_2`` object, without
            prompt fields (VoD detection; ``manifest`` must be None, no prompt file is read).

    Returns:
        :class:`SplitResult`.
    """
    if not with_prompts and manifest is not None:
        raise ValueError('with_prompts=False converts without prompts; pass no manifest')
    if missing_frames not in ('skip', 'error'):
        raise ValueError(f"missing_frames must be 'skip' or 'error', got {missing_frames!r}")
    if unknown_classes not in ('error', 'ignore'):
        raise ValueError(f"unknown_classes must be 'error' or 'ignore', got {unknown_classes!r}")
    num_feats = sensor_num_features(sensor)
    dirs = sensor_dirs(root, folder or sensor, part)
    labelled = part == 'training'
    result = SplitResult()
    extra = tuple(classes)
    frame_ids, result.repeated_frames = unique_ids(frame_ids)
    for frame_id in track(frame_ids, desc=f'create-data {part}'):  # stderr, terminals only
        files = _frame_files(dirs, frame_id)
        if not labelled:
            files.pop('label')
        present = {k: osp.isfile(p) for k, p in files.items()}
        if not any(present.values()):
            if missing_frames == 'error':
                raise InvalidInputError(
                    f'frame {frame_id} is listed in the split but has no files under '
                    f'{osp.join(root, folder or sensor, part)}'
                )
            result.skipped_frames.append(frame_id)
            continue
        if manifest is not None and frame_id not in manifest:
            result.frames_without_prompts.append(frame_id)
            continue
        if with_prompts and manifest is None and not labelled and not present['prompt']:
            result.frames_without_prompts.append(frame_id)
            continue
        needed = ['velodyne', 'calib'] + (
            ['label'] + ['prompt'] * with_prompts if manifest is None else []
        )
        for key in needed:
            if key in present and not present[key]:
                hint = ''
                if key == 'prompt' and not osp.isdir(osp.dirname(files[key])):
                    # the VoD release itself: Talk2Radar's prompt/ folders were not added
                    hint = '; no prompt/ folder: for plain VoD detection use --no-prompts'
                raise InvalidInputError(
                    f'{files[key]}: {_WHAT[key]} file not found (frame {frame_id}){hint}'
                )
        check_points_file(files['velodyne'], num_feats, full=validate_points)
        calib = read_calib(files['calib'])
        mats = calib_to_matrices(calib)
        image = find_image(dirs['image_2'], frame_id)
        height, width = read_image_shape(image) if image else VOD_IMAGE_SHAPE

        if manifest is None:
            objs = read_label_file(files['label']) if labelled else []
            prompt = read_prompt(files['prompt']) if with_prompts else None
            samples = [(prompt, objs, None)]
        else:
            samples = []
            label_lines = None
            for entry in manifest[frame_id]:
                objs = []
                if not labelled:
                    result.unlabelled_objects += len(entry.objects)
                    samples.append((entry.prompt, objs, entry.tags))
                    continue
                for j, o in enumerate(entry.objects):
                    if isinstance(o, str):
                        objs.append(parse_label_line(o, f'{entry.source} object {j}'))
                        continue
                    if label_lines is None:
                        label_lines = read_label_lines(files['label'])
                    if not 0 <= o < len(label_lines):
                        raise InvalidInputError(
                            f'{entry.source}: object index {o} out of range; '
                            f'{files["label"]} has {len(label_lines)} lines'
                        )
                    objs.append(parse_label_line(label_lines[o], f'{files["label"]}:{o + 1}'))
                samples.append((entry.prompt, objs, entry.tags))

        for k, (prompt, objs, tags) in enumerate(samples):
            source = files.get('label', '') if manifest is None else manifest[frame_id][k].source
            for obj in objs:
                if unknown_classes == 'error':
                    check_class_name(obj.name, source, extra)
            instances = [_instance(o, classes) for o in objs]
            result.ignored_instances += sum(i['bbox_label'] == -1 for i in instances)
            result.data_list.append(
                dict(
                    sample_idx=start_index + len(result.data_list),
                    frame_id=frame_id,
                    **_prompt_fields(frame_id, k, prompt, tags),
                    lidar_points=dict(
                        num_pts_feats=num_feats, lidar_path=relpath(files['velodyne'], root)
                    ),
                    images=dict(
                        CAM2=dict(
                            img_path=relpath(image, root) if image else None,
                            height=int(height),
                            width=int(width),
                            cam2img=mats['cam2img'].tolist(),
                            lidar2cam=mats['lidar2cam'].tolist(),
                            lidar2img=mats['lidar2img'].tolist(),
                        )
                    ),
                    calib=dict(
                        P2=calib['P2'].tolist(),
                        R0_rect=calib['R0_rect'].tolist(),
                        Tr_velo_to_cam=calib['Tr_velo_to_cam'].tolist(),
                    ),
                    instances=instances,
                )
            )
    return result


def _prompt_fields(
    frame_id: str, k: int, prompt: Optional[str], tags: Optional[Sequence[str]]
) -> dict:
    """``prompt_id``, ``prompt`` and ``prompt_tags`` of a frame's ``k``-th prompt.

    Nothing for ``prompt=None`` (a VoD sample).
    """
    if prompt is None:
        return {}
    return dict(
        prompt_id=f'{frame_id}_{k}',
        prompt=prompt,
        prompt_tags=list(tags) if tags is not None else infer_prompt_tags(prompt),
    )


def _log(msg: str) -> None:
    """Report progress and skips on mmengine's current logger, else on stdout.

    The logger is used when one exists (inside a runner); mmengine is never imported for it, so
    the command line stays light.
    """
    logging = sys.modules.get('mmengine.logging')
    if logging is not None and logging.MMLogger._instance_dict:
        logging.print_log(msg, logger='current')
    else:
        print(msg)


def _some(ids: Sequence[str], n: int = 10) -> str:
    return ', '.join(ids[:n]) + (' ...' if len(ids) > n else '')


#: Info file formats: ``pkl`` (mmdet3d's usual) or ``json`` (the same content as plain data,
#: which no reader can be tricked into executing; both are read by every reader).
INFO_FORMATS = ('pkl', 'json')


def write_pickles_atomically(outputs: Dict[str, object]) -> None:
    """Write each ``{path: obj}`` as ``mmengine.dump(obj, path)`` does (pickle protocol 2).

    A path ending in ``.json`` is written as JSON (UTF-8) instead.

    All or nothing (:func:`t2r_plugin.io.outputs.output_group`): every object is written to a
    temporary file beside its target first; only when every one is complete are they renamed
    in, and if one rename fails the others are rolled back. On any failure or interruption
    the temporary files are removed and the targets are left as they were.
    """
    with output_group():
        for path, obj in outputs.items():
            data = info_file_bytes(obj, path)
            atomic_write(path, lambda f, data=data: f.write(data))


def info_file_name(split: str, with_prompts: bool = True, info_format: str = 'pkl') -> str:
    """The info file of a split (``talk2radar_infos_<split>.pkl``; ``vod_...`` without prompts)."""
    return f'{"talk2radar" if with_prompts else "vod"}_infos_{split}.{info_format}'


def find_split_files(
    folder: SensorFolder, splits: Sequence[str], log: Callable[[str], None] = _log
) -> Tuple[Dict[str, str], List[str]]:
    """The split file of each split: the sensor folder's ``ImageSets/`` first, then the root's.

    Split files in both places that list different frames are reported with ``log``.

    Returns:
        ``({split: split file}`` for the splits that have one, every place looked at``)``.

    Raises:
        InvalidInputError: A split path that exists but is not a file.
    """
    found: Dict[str, str] = {}
    looked: List[str] = []
    for split in splits:
        candidates = folder.split_files(split)
        looked += candidates
        present = []
        for path in candidates:
            if osp.exists(path) and not osp.isfile(path):
                raise InvalidInputError(f'{path}: split file is not a file')
            if osp.isfile(path):
                present.append(path)
        if not present:
            continue
        found[split] = present[0]
        if len(present) == 2 and read_split(present[0]) != read_split(present[1]):
            log(
                f'create-data: warning: {split}: {present[0]} and {present[1]} list different '
                f"frames; using {present[0]} (the sensor folder's)"
            )
    return found, looked


def check_split_leakage(split_ids: Dict[str, List[str]], split_files: Dict[str, str]) -> None:
    """Refuse a frame listed in two splits, naming both split files."""
    owner: Dict[str, str] = {}
    for split, ids in split_ids.items():
        leaked: Dict[str, List[str]] = OrderedDict()
        for frame_id in ids:
            other = owner.setdefault(frame_id, split)
            if other != split:
                leaked.setdefault(other, []).append(frame_id)
        for other, frames in leaked.items():
            frames = sorted(set(frames))
            raise InvalidInputError(
                f'split leakage: {len(frames)} frame(s) are listed in both '
                f'{split_files[other]} and {split_files[split]}: {_some(frames)}'
            )


def _prepare_out_dir(out_dir: str) -> bool:
    """Create ``out_dir`` if needed and make sure files can be written there.

    Returns:
        Whether the folder was created (removed again when the run fails).
    """
    if osp.exists(out_dir) and not osp.isdir(out_dir):
        raise InvalidInputError(f'{out_dir}: output folder is an existing file')
    created = not osp.exists(out_dir)
    try:
        os.makedirs(out_dir, exist_ok=True)
        probe_writable(out_dir)
    except OSError as err:
        raise InvalidInputError(
            f'{out_dir}: cannot write the output folder ({describe_os_error(err)})'
        ) from None
    return created


def create_info_files(
    root: str,
    sensor: Optional[str] = None,
    out_dir: str = '',
    manifest: Optional[str] = None,
    classes: Sequence[str] = DEFAULT_CLASSES,
    splits: Sequence[str] = SPLITS,
    missing_frames: str = 'skip',
    unknown_classes: str = 'error',
    validate_points: bool = True,
    with_prompts: bool = True,
    info_format: str = 'pkl',
    log: Optional[Callable[[str], None]] = None,
) -> Dict[str, str]:
    """Write ``<out_dir>/talk2radar_infos_<split>.pkl`` for every split that converts.

    Args:
        root: The dataset root (holding ``<sensor>/``) or the sensor folder itself; see
            :func:`~t2r_plugin.io.vod_release.find_sensor_folder`.
        sensor: Point sensor; None takes it from a sensor folder's name, else
            ``radar_5frames``.
        out_dir: Output folder (created).
        manifest: JSONL manifest; None uses ``prompts.jsonl`` of the sensor folder or of the
            dataset root when one exists, else the one-prompt-per-frame release layout.
        classes: Configured classes (label indices; others are kept with label -1).
        splits: Split names to convert; ``test`` is read from ``testing/``.
        missing_frames: See :func:`convert_split`.
        unknown_classes: See :func:`convert_split`.
        validate_points: See :func:`convert_split`.
        with_prompts: False: VoD detection infos ``<out_dir>/vod_infos_<split>.pkl``, one
            sample per frame with every object, no prompts read (see :func:`convert_split`;
            ``manifest`` must be None, a ``prompts.jsonl`` present is not used).
        info_format: ``pkl`` or ``json`` (``talk2radar_infos_<split>.json``: the same content,
            plain data; see docs/data.md, "Trusted and untrusted files").
        log: Where progress, skips and warnings go, one line per call (the command line
            passes ``print``); None: mmengine's current logger inside a runner, else stdout.

    Returns:
        ``{split: written info file}``.

    Raises:
        InvalidInputError: Bad input naming the file (and line); no split file anywhere or no
            sample converted (naming the places looked at); an operating-system error (naming
            the path). Nothing is written then.
    """
    if not out_dir:
        raise InvalidInputError('no output folder given')
    if info_format not in INFO_FORMATS:
        raise InvalidInputError(f'info_format must be one of {INFO_FORMATS}, got {info_format!r}')
    if not with_prompts and manifest is not None:
        raise InvalidInputError(
            f'{manifest}: a prompt manifest was given, but the conversion is without prompts '
            f'(--no-prompts); give one or the other'
        )
    try:
        return _create_info_files(
            root,
            sensor,
            out_dir,
            manifest,
            splits,
            dict(
                classes=classes,
                missing_frames=missing_frames,
                unknown_classes=unknown_classes,
                validate_points=validate_points,
                with_prompts=with_prompts,
            ),
            info_format,
            log or _log,
        )
    except OSError as err:
        raise InvalidInputError(describe_os_error(err, out_dir)) from None


def _create_info_files(
    root: str,
    sensor: Optional[str],
    out_dir: str,
    manifest: Optional[str],
    splits: Sequence[str],
    options: dict,
    info_format: str = 'pkl',
    log: Callable[[str], None] = _log,
) -> Dict[str, str]:
    """:func:`create_info_files`; ``options`` are the keyword arguments of convert_split."""
    folder = find_sensor_folder(root, sensor)
    sensor = folder.sensor
    if osp.normpath(folder.root) != osp.normpath(root):
        log(
            f'create-data: {root} is the {folder.name!r} sensor folder; info paths are '
            f'relative to {folder.root} (the data_root of the configs)'
        )
    if folder.name != sensor:
        log(f'create-data: {sensor}: reading the folder {folder.path}')
    if manifest is None and options['with_prompts']:
        for candidate in (
            osp.join(folder.path, MANIFEST_NAME),
            osp.join(folder.root, MANIFEST_NAME),
        ):
            if osp.isfile(candidate):
                manifest = candidate
                break
            if osp.lexists(candidate):  # a folder, FIFO or broken link: not read, say so
                raise InvalidInputError(
                    f'{candidate}: the prompt manifest is not a regular file; replace it with '
                    f'the JSONL file, or pass --manifest'
                )
    prompts = read_manifest(manifest) if manifest is not None else None
    if prompts is not None:
        log(f'create-data: prompts from manifest {manifest}')
        if prompts.repeated_lines:
            log(
                f'create-data: warning: {len(prompts.repeated_lines)} manifest line(s) repeat an '
                f'earlier line exactly and were used once: '
                + _some(
                    [f'{a} (= line {b.rsplit(":", 1)[1]})' for a, b in prompts.repeated_lines], 5
                )
            )
    split_files, looked = find_split_files(folder, splits, log)
    if not split_files:
        raise InvalidInputError(
            f'no split file found for {folder.path} (looked for {", ".join(looked)})'
        )
    split_ids = {split: read_split(path) for split, path in split_files.items()}
    check_split_leakage(split_ids, split_files)
    created = _prepare_out_dir(out_dir)
    try:
        outputs, missing = {}, [s for s in splits if s not in split_files]
        for split, path in split_files.items():
            info = _convert_one(folder, split, path, split_ids[split], prompts, options, log)
            if info is None:
                missing.append(split)
            else:
                name = info_file_name(split, options['with_prompts'], info_format)
                outputs[osp.join(out_dir, name)] = info
        if not outputs:
            raise InvalidInputError(
                f'nothing converted from {folder.path}: no split gave a sample (split files '
                f'{", ".join(split_files.values())}; see the lines above)'
            )
        write_pickles_atomically(outputs)
    except BaseException:
        if created and not os.listdir(out_dir):
            os.rmdir(out_dir)
        raise
    written = {}
    for path, info in outputs.items():
        split = info['metainfo']['split']
        written[split] = path
        log(f'create-data: {split}: {len(info["data_list"])} samples -> {path}')
    for split in missing:
        stale = osp.join(out_dir, info_file_name(split, options['with_prompts'], info_format))
        note = (
            f'; {stale} is from an earlier run and was left as it was' if osp.exists(stale) else ''
        )
        log(f'create-data: warning: split "{split}" missing: not written{note}')
    if prompts is not None:
        listed = {f for ids in split_ids.values() for f in ids}
        unlisted = [f for f in prompts if f not in listed]
        if unlisted:
            log(
                f'create-data: {len(unlisted)} manifest frame(s) are in none of the split files '
                f'and were not used: {_some(unlisted)}'
            )
    return written


def _convert_one(
    folder: SensorFolder,
    split: str,
    split_file: str,
    frame_ids: List[str],
    prompts: Optional[Manifest],
    options: dict,
    log: Callable[[str], None] = _log,
) -> Optional[dict]:
    """The info file content of one split, or None when it converts to no sample (logged)."""
    part = SPLIT_PARTS.get(split, 'training')
    log(f'create-data: {split}: {len(frame_ids)} frame ids from {split_file}')
    classes = options['classes']
    result = convert_split(
        folder.root, folder.sensor, frame_ids, prompts, part=part, folder=folder.name, **options
    )
    part_dir = osp.join(folder.path, part)
    if result.repeated_frames:
        log(
            f'create-data: warning: {split_file}: {len(result.repeated_frames)} frame(s) listed '
            f'more than once, converted once: {_some(result.repeated_frames)}'
        )
    if result.skipped_frames:
        elsewhere = ''
        if part == 'testing' and any(
            osp.isfile(osp.join(folder.path, 'training', 'velodyne', f + '.bin'))
            for f in result.skipped_frames
        ):
            elsewhere = ' (they are under training/; the release keeps test frames in testing/)'
        log(
            f'create-data: {split}: skipped {len(result.skipped_frames)} frame(s) listed in '
            f'{split_file} but absent from {part_dir}{elsewhere}: {_some(result.skipped_frames)}'
        )
    if result.frames_without_prompts:
        where = 'manifest prompt' if prompts is not None else f'prompt file in {part_dir}/prompt'
        log(
            f'create-data: {split}: {len(result.frames_without_prompts)} frame(s) have no '
            f'{where}, not converted: {_some(result.frames_without_prompts)}'
        )
    if result.unlabelled_objects:
        log(
            f'create-data: warning: {split}: the manifest gives {result.unlabelled_objects} '
            f'object(s) for frames of {part_dir}, not used (test frames carry no instances)'
        )
    if part == 'testing' and osp.isdir(osp.join(part_dir, 'label_2')):
        log(
            f'create-data: {split}: {part_dir}/label_2 is not read (test frames carry no instances)'
        )
    if not result.data_list:
        log(f'create-data: warning: {split}: no sample converted from {split_file}')
        return None
    num_frames = len({d['frame_id'] for d in result.data_list})
    if part == 'training' and not any(d.get('instances') for d in result.data_list):
        # a labelled split without a single object: empty label files, or the wrong folder
        log(
            f'create-data: warning: {split}: no sample has an object (every label file in '
            f'{part_dir}/label_2 is empty); training and evaluation on it learn or score nothing'
        )
    log(
        f'create-data: {split}: {len(result.data_list)} samples from {num_frames} frames'
        + (
            f', {result.ignored_instances} instance(s) outside {list(classes)} kept as ignored'
            if part == 'training'
            else ' (prompts only: no labels in testing/)'
            if options['with_prompts']
            else ' (no labels in testing/)'
        )
    )
    metainfo = dict(
        dataset='Talk2Radar' if options['with_prompts'] else 'VoD',
        info_version=INFO_VERSION,
        sensor=folder.sensor,
        classes=list(classes),
        data_root=osp.abspath(folder.root),
        split=split,
        has_labels=part == 'training',
    )
    return dict(metainfo=metainfo, data_list=result.data_list)
