"""Functional evaluation (numpy; no mmengine): the protocols the metrics and ``t2r eval`` run.

* :mod:`.vod_eval`: VoD-exact 3D / BEV / 2D AP and AOS (EAA, DCA, depth bins);
* :mod:`.annotations`: KITTI camera annotations (from instances, from predictions, to files);
* :mod:`.label_dirs`: label folders (ground-truth folders, safe output folders);
* :mod:`.talk2car_eval`: Talk2Car grounding AP_A / AP_B (matching, AP, IoU thresholds);
* :mod:`.prompt_following`: counterfactual prompt pairs and their contrasts (does an answer
  follow side, depth, motion, speed and class).

Import the module you need; this package imports nothing.
"""
