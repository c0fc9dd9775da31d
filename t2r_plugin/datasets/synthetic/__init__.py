"""A synthetic Talk2Radar dataset: physically consistent 4D-radar scenes with grounded prompts.

Modules: :mod:`.grammar` (the prompt grammar), :mod:`.scene` (agents, radar returns, labels,
:func:`synthesize_frame`) and :mod:`.writer` (files, :func:`generate_dataset`); and
:mod:`.talk2car`, a synthetic Talk2Car set (nuScenes tables, sweeps and commands) for the
Talk2Car converter, dataset and metric. Light: numpy only, so ``t2r synth`` imports no torch.

The output has the layout of the Talk2Radar / VoD release and is read by the converter
unchanged; each sensor folder (any of ``radar``, ``radar_3_scans``, ``radar_5frames``,
``radar_5_scans``, ``lidar``; several folders show the same scenes) is a KITTI root::

    <out>/<sensor>/ImageSets/{train,val,test}.txt      60 / 15 / 25 % of the frames
    <out>/<sensor>/training/velodyne/<id>.bin          train + val frames: float32 N x 7 radar
                                                       (x, y, z, RCS, v_r, v_r_compensated,
                                                       time) or N x 4 LiDAR (x, y, z,
                                                       reflectance)
    <out>/<sensor>/training/calib/<id>.txt             VoD-like calibration (sensor -> camera)
    <out>/<sensor>/training/label_2/<id>.txt           referents of the frame's first prompt
    <out>/<sensor>/training/prompt/<id>.txt            the frame's first prompt
    <out>/<sensor>/training/image_2/<id>.jpg           a plain 1936 x 1216 image
    <out>/<sensor>/testing/{velodyne,calib,prompt,image_2}/   test frames: no label_2
    <out>/ImageSets/{train,val,test}.txt               optional (``root_imagesets``)
    <out>/prompts.jsonl                                every prompt: {"frame", "prompt",
                                                       "objects", "tags"} (test frames: no
                                                       objects)

What makes grounding learnable is that the referents differ from the other objects in what
the radar sees:

- *Class*: cars, cyclists and pedestrians have class-typical sizes, point counts (the paper's
  per-class means, decreasing with range) and RCS (car > cyclist > pedestrian).
- *Position*: lanes, bike lanes, sidewalks and crossings put objects left / ahead / right of
  the ego vehicle at 3-48 m; the prompt's side and depth words are evaluated on the box
  centre.
- *Motion*: ``v_r_compensated`` is the radial component of the object's ground velocity and
  ``v_r`` that of its velocity relative to the moving ego vehicle; in the accumulated scans
  (``time`` = 0, -1, ...) a moving object's earlier returns sit where it was then, so speed
  also shows as a trail.

Clutter (road returns, building facades, poles) and ghost points fill the radar's +-60 deg
field of view. Agents are placed inside the camera image (VoD annotates the camera field of
view), at most 28 deg off the radar axis.

The scenes are exact: referents are the objects that satisfy the prompt's
:class:`~t2r_plugin.datasets.synthetic.grammar.GroundingQuery`, and a query is only used when
no object of its class sits near one of its decision boundaries. Everything is deterministic for a
seed (each frame has its own generator seeded by ``(seed, frame_index)``, so
:func:`synthesize_frame` rebuilds any single frame, with per-point object ownership).
"""

from .scene import SyntheticFrame, SyntheticObject, SyntheticPrompt, synthesize_frame
from .writer import generate_dataset, split_frames

__all__ = [
    'generate_dataset',
    'synthesize_frame',
    'split_frames',
    'SyntheticFrame',
    'SyntheticObject',
    'SyntheticPrompt',
]
