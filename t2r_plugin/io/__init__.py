"""File formats read and written by t2r-plugin (light: numpy only).

* :mod:`.kitti`: the one reader / writer of KITTI label lines and calibration files;
* :mod:`.geometry`: the camera geometry of KITTI boxes (angles, corners, projection,
  near-plane and image clipping);
* :mod:`.vod_release`: point files and the Talk2Radar / VoD release layout;
* :mod:`.safe_load`: info files read without executing them (pickle allowlist, JSON), and ids
  that may name files;
* :mod:`.outputs`: atomic writes (files and folders).

Import the module you need; this package imports nothing.
"""
