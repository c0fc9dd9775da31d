"""Pictures of prompts, points and boxes.

The camera view beside the BEV of a :class:`Scene` (what to draw), interactive 3D pages, and
mmdet3d's visualizer integration.
"""

from t2r_plugin.visualization.bev import render_bev
from t2r_plugin.visualization.content import Scene
from t2r_plugin.visualization.html import scene_page, write_html
from t2r_plugin.visualization.scene import render_scene, scene_figure
from t2r_plugin.visualization.visualizer import Talk2RadarVisualizer

__all__ = [
    'Scene',
    'render_bev',
    'render_scene',
    'scene_figure',
    'scene_page',
    'write_html',
    'Talk2RadarVisualizer',
]
