"""The mmengine metrics (METRICS), each a short subclass of :class:`InfoFileMetric`.

* :mod:`.base`: :class:`InfoFileMetric`, a metric that reads the evaluated dataset's info
  file (``ann_file`` resolution, loading, ``sample_idx -> info``);
* :mod:`.base_vod_metric`: :class:`BaseVoDMetric`, the VoD protocol on an info file's samples;
* :mod:`.talk2radar_metric`: :class:`Talk2RadarMetric` (with the paper's breakdowns);
* :mod:`.vod_metric`: :class:`VoDMetric` (the official VoD benchmark);
* :mod:`.talk2car_metric`: :class:`Talk2CarMetric` (Talk2Car grounding AP_A / AP_B).

Importing this package registers the three metrics.
"""

from .base import InfoFileMetric
from .base_vod_metric import SUBMISSION_MARKER, BaseVoDMetric
from .talk2car_metric import Talk2CarMetric
from .talk2radar_metric import Talk2RadarMetric
from .vod_metric import VoDMetric

__all__ = [
    'InfoFileMetric',
    'BaseVoDMetric',
    'Talk2RadarMetric',
    'VoDMetric',
    'Talk2CarMetric',
    'SUBMISSION_MARKER',
]
