"""Talk2Radar evaluation: VoD-exact AP / AOS, KITTI label files, and the mmengine metric."""
from .kitti_format import (annotation_from_instances, annotation_to_camera_boxes,
                           empty_annotation, format_label_lines, parse_label_lines,
                           predictions_to_annotation, read_label_file, write_label_file)
from .metric import Talk2RadarMetric
from .vod_eval import (DEPTH_BINS, DRIVING_CORRIDOR, ENTIRE_AREA, EVAL_CLASSES, EvalArea,
                       Talk2RadarEvalWarning, VoDEvaluator, depth_bin_area,
                       evaluate_annotations, evaluate_label_folders, format_table)

__all__ = [
    'Talk2RadarMetric', 'VoDEvaluator', 'EvalArea', 'Talk2RadarEvalWarning',
    'evaluate_annotations', 'evaluate_label_folders', 'format_table', 'depth_bin_area',
    'ENTIRE_AREA', 'DRIVING_CORRIDOR', 'DEPTH_BINS', 'EVAL_CLASSES',
    'annotation_from_instances', 'annotation_to_camera_boxes', 'empty_annotation',
    'format_label_lines', 'parse_label_lines', 'predictions_to_annotation', 'read_label_file',
    'write_label_file',
]
