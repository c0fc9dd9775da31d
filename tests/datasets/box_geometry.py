"""Points in boxes, computed independently of mmdet3d (for checks of transforms and
converters)."""

import numpy as np


def inside(points, boxes, margin=0.0):
    """(N, M) bool: point n inside bottom-centred box m (shrunk by ``margin`` m)."""
    xyz = np.asarray(points[:, :3], dtype=np.float64)
    b = np.asarray(boxes, dtype=np.float64)
    d = xyz[:, None, :] - b[None, :, :3]
    c, s = np.cos(-b[:, 6]), np.sin(-b[:, 6])
    lx = d[..., 0] * c - d[..., 1] * s
    ly = d[..., 0] * s + d[..., 1] * c
    return (
        (np.abs(lx) <= b[:, 3] / 2 - margin)
        & (np.abs(ly) <= b[:, 4] / 2 - margin)
        & (d[..., 2] >= margin)
        & (d[..., 2] <= b[:, 5] - margin)
    )
