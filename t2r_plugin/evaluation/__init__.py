"""Evaluation: functional protocols apart from the mmengine metrics (as mmdet3d's).

* ``functional/``: numpy functions, no mmengine: the VoD-exact AP / AOS
  (:mod:`~t2r_plugin.evaluation.functional.vod_eval`, also ``t2r eval``), KITTI annotations
  (:mod:`~t2r_plugin.evaluation.functional.annotations`), label folders
  (:mod:`~t2r_plugin.evaluation.functional.label_dirs`) and Talk2Car grounding AP
  (:mod:`~t2r_plugin.evaluation.functional.talk2car_eval`);
* ``metrics/``: the METRICS (:class:`InfoFileMetric`, the base of a metric that reads the
  evaluated dataset's info file; :class:`BaseVoDMetric`, :class:`Talk2RadarMetric`,
  :class:`VoDMetric`, :class:`Talk2CarMetric`).

Light: the public names below are imported on first access (PEP 562), so ``t2r eval``
(numpy only) imports no torch. :mod:`t2r_plugin.registration` imports the metrics.
"""

from typing import Dict

from t2r_plugin.lazy import lazy_attributes

_METRICS = 't2r_plugin.evaluation.metrics'
_VOD_EVAL = 't2r_plugin.evaluation.functional.vod_eval'
_ANNOTATIONS = 't2r_plugin.evaluation.functional.annotations'

#: public name -> module that defines it
_EXPORTS: Dict[str, str] = {
    'InfoFileMetric': _METRICS,
    'BaseVoDMetric': _METRICS,
    'Talk2RadarMetric': _METRICS,
    'VoDMetric': _METRICS,
    'Talk2CarMetric': _METRICS,
    'VoDEvaluator': _VOD_EVAL,
    'EvalArea': _VOD_EVAL,
    'evaluate_annotations': _VOD_EVAL,
    'evaluate_label_folders': _VOD_EVAL,
    'format_table': _VOD_EVAL,
    'depth_bin_area': _VOD_EVAL,
    'ENTIRE_AREA': _VOD_EVAL,
    'DRIVING_CORRIDOR': _VOD_EVAL,
    'DEPTH_BINS': _VOD_EVAL,
    'EVAL_CLASSES': _VOD_EVAL,
    'Annotation': _ANNOTATIONS,
    'annotation_from_instances': _ANNOTATIONS,
    'predictions_to_annotation': _ANNOTATIONS,
    'read_annotation': _ANNOTATIONS,
    'write_annotation': _ANNOTATIONS,
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS)
