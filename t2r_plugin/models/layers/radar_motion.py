"""What the radar measures of motion, per BEV cell: Doppler and the trails of accumulated scans.

A 4D radar gives every point its compensated radial velocity ``v_r_compensated`` (positive:
moving away), and the accumulated folders (``radar_5frames``: ``time`` = 0, -1, ..., -4 scans)
show a moving object's earlier returns where it was then. "Approaching", "moving away",
"stationary", "crossing" and "faster than 5 m/s" are properties of these two quantities, which a
translation-equivariant backbone may or may not keep in its channels. This operator computes
them explicitly, for modules that condition on motion
(:class:`~t2r_plugin.models.text_fusion.PromptHeatmapPrior`). Per cell, over the points within
a ``kernel x kernel`` window of cells around it (an object's centre cell need not hold a point):

* ``log(1 + n)``: how many points the window holds;
* the mean compensated radial velocity, its magnitude, and the mean of the points' magnitudes
  (m/s: a crossing object's returns keep some radial velocity, of either sign over its
  body, a stationary one's none);
* the trail velocity: the least-squares slope of the points' x and y against their scan time,
  in m/s (``scan_period`` s per scan), split into its radial component (along the cell's line of
  sight, positive away), its tangential magnitude, and its speed. Points of one scan spread
  over the object's body, so the slope is noisy for small objects; the Doppler channels are
  exact but radial;
* whether the window holds any point;
* with ``extremes=True``, three more: the largest per-cell mean compensated radial velocity in
  the window (of ``extremes_kernel`` cells, by default ``kernel``) on the moving-away side
  (``max(0, v)``), the largest on the approaching side (``max(0, -v)``), and the largest
  per-cell mean magnitude. A window mean is diluted by the static returns around an object,
  and a moving-away object's returns lie on its rear face and its earlier positions, all
  nearer the sensor than its centre: a window wide enough to reach them averages in more
  road. The window's extremes of cell means are not diluted;
* with ``doppler_profile=True``, two more, over a window of ``profile_kernel`` cells (by
  default ``kernel``): the spread (standard deviation) of the points' compensated radial
  velocities, and the magnitude of the tangential velocity read from how the radial velocity
  varies with azimuth across the window. A rigid body moving at ``v`` gives a return at
  azimuth ``θ`` the radial velocity ``v_r(θ) = v_x cos θ + v_y sin θ``, whose derivative
  ``dv_r/dθ`` is the velocity's tangential component: the least-squares slope of ``v_r``
  against ``θ`` (m/s per rad), shrunk towards 0 by a ridge of ``profile_ridge`` rad² where
  the returns span little azimuth. It needs one scan only, and unlike the trail it is not
  biased towards 0 by a window smaller than the object (a car crossing 20 m ahead at 7 m/s
  changes its returns' radial velocity by 0.35 m/s per metre of its side, cars' Doppler noise
  is 0.05 m/s in the synthetic set). The spread tells a pedestrian's or cyclist's limbs and
  wheels (micro-Doppler) from a standing one, whose returns all share one velocity.

Velocities are divided by ``velocity_scale`` (m/s) so that the channels are about unit size.
"""

from __future__ import annotations

from typing import List, Optional, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ['NUM_MOTION_CHANNELS', 'motion_channels', 'radar_motion_map']

#: Channels of :func:`radar_motion_map` (without ``extremes``).
NUM_MOTION_CHANNELS = 8
#: Channels ``extremes=True`` adds after them.
NUM_EXTREME_CHANNELS = 3
#: Channels ``doppler_profile=True`` adds after those.
NUM_PROFILE_CHANNELS = 2
_MIN_TIME_VARIANCE = 0.1  # scans²: below this a window has (about) one scan, no trail


def motion_channels(extremes: bool = False, doppler_profile: bool = False) -> int:
    """How many channels :func:`radar_motion_map` gives with these options."""
    return (
        NUM_MOTION_CHANNELS
        + (NUM_EXTREME_CHANNELS if extremes else 0)
        + (NUM_PROFILE_CHANNELS if doppler_profile else 0)
    )


def radar_motion_map(
    points: Sequence[Optional[Tensor]],
    point_cloud_range: Sequence[float],
    height: int,
    width: int,
    velocity_column: int = 5,
    time_column: Optional[int] = 6,
    scan_period: float = 0.077,
    kernel: int = 3,
    velocity_scale: float = 5.0,
    extremes: bool = False,
    extremes_kernel: Optional[int] = None,
    doppler_profile: bool = False,
    profile_kernel: Optional[int] = None,
    profile_ridge: float = 1e-3,
) -> Tensor:
    """Per-cell Doppler and trail velocity of the radar points of every sample.

    Args:
        points (Sequence[Tensor]): ``B`` clouds ``(N_i, C)`` (x, y first, metres; rows along y
            and columns along x of the map, as mmdet3d's ``PointPillarsScatter``); an empty
            cloud or None gives zeros.
        point_cloud_range (Sequence[float]): ``[x0, y0, z0, x1, y1, z1]`` (m) the map covers.
        height (int): Rows ``H``.
        width (int): Columns ``W``.
        velocity_column (int): Column of the compensated radial velocity (m/s).
        time_column (int, optional): Column of the scan time (0, -1, ... scans); None: no trail
            channels (zeros), e.g. a single-scan folder.
        scan_period (float): Seconds per scan (VoD's radar: about 13 Hz).
        kernel (int): Odd window size in cells.
        velocity_scale (float): Velocities are given in units of this many m/s.
        extremes (bool): Add the window's extremes of the per-cell mean velocities (module
            docstring).
        extremes_kernel (int, optional): Odd window size in cells of the extremes (None: the
            same as ``kernel``): the means can stay local to the cell while the extremes reach
            an object's rear face and earlier positions.
        doppler_profile (bool): Add the Doppler spread and the tangential velocity of the
            radial velocity's azimuth profile (module docstring).
        profile_kernel (int, optional): Odd window size in cells of those two (None: the same
            as ``kernel``).
        profile_ridge (float): Ridge (rad²) added to the summed squared azimuth deviations of
            the profile's slope: a window whose returns span ``Σ(θ - θ̄)²`` rad² keeps the
            share ``Σ(θ - θ̄)² / (Σ(θ - θ̄)² + profile_ridge)`` of its slope.

    Returns:
        Tensor: ``(B, motion_channels(extremes, doppler_profile), H, W)``.

    Raises:
        ValueError: A cloud without the columns, an even or non-positive kernel, or a
            non-positive scan period, scale or ridge.
    """
    if extremes_kernel is None:
        extremes_kernel = kernel
    if profile_kernel is None:
        profile_kernel = kernel
    for name, k in (
        ('kernel', kernel),
        ('extremes_kernel', extremes_kernel),
        ('profile_kernel', profile_kernel),
    ):
        if k < 1 or k % 2 == 0:
            raise ValueError(f'radar_motion_map: {name} must be odd and positive, got {k}')
    if scan_period <= 0 or velocity_scale <= 0:
        raise ValueError(
            f'radar_motion_map: scan_period and velocity_scale must be positive, got '
            f'{scan_period} and {velocity_scale}'
        )
    if profile_ridge <= 0:
        raise ValueError(f'radar_motion_map: profile_ridge must be positive, got {profile_ridge}')
    x0, y0, _, x1, y1, _ = (float(v) for v in point_cloud_range)
    device = next((p.device for p in points if p is not None), torch.device('cpu'))
    sums: List[Tensor] = []
    # per cell: n, Σv, Σ|v|, Σt, Σt², Σx, Σy, Σtx, Σty (t in s, x and y in m; float32 keeps the
    # covariances to ~1e-6 m·s at 50 m), then with the profile Σv², Σθ, Σθ², Σθv (θ the
    # azimuth, rad, within ±π/2 in front: float32 keeps Σ(θ - θ̄)² to ~1e-6 rad² for 100 returns)
    num_sums = 13 if doppler_profile else 9
    for i, pts in enumerate(points):
        canvas = torch.zeros(num_sums, height * width, device=device)
        if pts is not None and pts.shape[0]:
            need = max(velocity_column, time_column if time_column is not None else 0)
            if pts.dim() != 2 or pts.shape[1] <= need:
                raise ValueError(
                    f'radar_motion_map: cloud {i} has shape {tuple(pts.shape)}; expected '
                    f'(N, > {need}) with the radial velocity in column {velocity_column}'
                    + (f' and the scan time in column {time_column}' if time_column else '')
                )
            pts = pts.float()
            col = torch.floor((pts[:, 0] - x0) / (x1 - x0) * width).long()
            row = torch.floor((pts[:, 1] - y0) / (y1 - y0) * height).long()
            keep = (col >= 0) & (col < width) & (row >= 0) & (row < height)
            keep &= torch.isfinite(pts[:, :2]).all(1) & torch.isfinite(pts[:, velocity_column])
            pts, col, row = pts[keep], col[keep], row[keep]
            t = pts[:, time_column] if time_column is not None else torch.zeros_like(pts[:, 0])
            t = torch.nan_to_num(t) * scan_period
            x, y, v = pts[:, 0], pts[:, 1], pts[:, velocity_column]
            values = [torch.ones_like(v), v, v.abs(), t, t * t, x, y, t * x, t * y]
            if doppler_profile:
                theta = torch.atan2(y, x)
                values += [v * v, theta, theta * theta, theta * v]
            values = torch.stack(values)
            canvas.index_add_(1, row * width + col, values)
        sums.append(canvas.view(num_sums, height, width))
    s = torch.stack(sums)  # (B, num_sums, H, W)
    profile = (
        _doppler_profile(s, profile_kernel, profile_ridge) / velocity_scale
        if doppler_profile
        else None
    )
    extreme = None
    if extremes:
        cell_n = s[:, 0].clamp(min=1.0)
        cell_v = s[:, 1] / cell_n  # 0 where a cell is empty
        cell_abs = s[:, 2] / cell_n
        cells = torch.stack([cell_v.clamp(min=0), (-cell_v).clamp(min=0), cell_abs], 1)
        extreme = F.max_pool2d(cells, extremes_kernel, stride=1, padding=extremes_kernel // 2)
        extreme = extreme / velocity_scale
    s = _window_sums(s[:, :9], kernel)
    n = s[:, 0]
    safe = n.clamp(min=1.0)
    mean_v = s[:, 1] / safe
    mean_abs_v = s[:, 2] / safe
    mean_t = s[:, 3] / safe
    var_t = s[:, 4] / safe - mean_t**2
    cov_x = s[:, 7] / safe - mean_t * s[:, 5] / safe
    cov_y = s[:, 8] / safe - mean_t * s[:, 6] / safe
    has_trail = (n >= 2) & (var_t > _MIN_TIME_VARIANCE * scan_period**2)
    denom = var_t.clamp(min=1e-12)
    vx = torch.where(has_trail, cov_x / denom, torch.zeros_like(cov_x))
    vy = torch.where(has_trail, cov_y / denom, torch.zeros_like(cov_y))
    xs = x0 + (torch.arange(width, device=device, dtype=torch.float32) + 0.5) * (x1 - x0) / width
    ys = y0 + (torch.arange(height, device=device, dtype=torch.float32) + 0.5) * (y1 - y0) / height
    gy, gx = torch.meshgrid(ys, xs, indexing='ij')
    r = torch.hypot(gx, gy).clamp(min=1e-3)
    ux, uy = gx / r, gy / r
    radial = vx * ux + vy * uy
    tangential = (vy * ux - vx * uy).abs()
    speed = torch.hypot(vx, vy)
    out = torch.stack(
        [
            torch.log1p(n),
            mean_v / velocity_scale,
            mean_v.abs() / velocity_scale,
            mean_abs_v / velocity_scale,
            radial / velocity_scale,
            tangential / velocity_scale,
            speed / velocity_scale,
            (n > 0).float(),
        ],
        dim=1,
    )
    return torch.cat([out] + [c for c in (extreme, profile) if c is not None], 1)


def _window_sums(s: Tensor, kernel: int) -> Tensor:
    """Per-cell sums ``(B, K, H, W)`` pooled over the ``kernel x kernel`` window of cells."""
    return F.avg_pool2d(s, kernel, stride=1, padding=kernel // 2) * (kernel * kernel)


def _doppler_profile(s: Tensor, kernel: int, ridge: float) -> Tensor:
    """Doppler spread and azimuth-profile tangential speed ``(B, 2, H, W)`` (m/s).

    Args:
        s (Tensor): The per-cell sums of :func:`radar_motion_map` ``(B, 13, H, W)``.
        kernel (int): Window size in cells.
        ridge (float): Added to ``Σ(θ - θ̄)²`` (rad²) before dividing.
    """
    w = _window_sums(s[:, [0, 1, 9, 10, 11, 12]], kernel)
    n, sv, svv, st, stt, stv = w.unbind(1)
    safe = n.clamp(min=1.0)
    spread = (svv / safe - (sv / safe) ** 2).clamp(min=0).sqrt()
    spread = torch.where(n >= 2, spread, torch.zeros_like(spread))
    # Σ(θ - θ̄)(v - v̄) and Σ(θ - θ̄)²: the slope's numerator and denominator
    cov = stv - st * sv / safe
    var = (stt - st * st / safe).clamp(min=0)
    slope = cov / (var + ridge)
    tangential = torch.where(n >= 3, slope.abs(), torch.zeros_like(slope))
    return torch.stack([spread, tangential], 1)
