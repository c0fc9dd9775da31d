"""radar_motion_map: the per-cell Doppler and trail velocity, against an independent numpy
computation on a hand-built cloud, and on the synthetic generator's objects."""

import math

import numpy as np
import pytest
import torch

from t2r_plugin.datasets.synthetic import synthesize_frame
from t2r_plugin.models.layers.radar_motion import (
    NUM_MOTION_CHANNELS,
    motion_channels,
    radar_motion_map,
)

PCR = [0, -10.0, -3, 20.0, 10.0, 2]  # 1 m cells on a 20 x 20 map


def trail(center, velocity, scan_period, scans=5, per_scan=4, v_comp=0.0):
    """Points of an object moving at ``velocity`` (m/s), ``per_scan`` returns per scan."""
    rows = []
    for k in range(scans):
        cx = center[0] - k * scan_period * velocity[0]
        cy = center[1] - k * scan_period * velocity[1]
        for j in range(per_scan):
            # a fixed spread over the body, the same in every scan
            rows.append([cx + 0.1 * (j - 1.5), cy + 0.05 * j, 0.5, 1.0, 0.0, v_comp, -k])
    return np.array(rows, dtype=np.float32)


def reference(points, cell_x, cell_y, kernel, scan_period):
    """The window statistics of one cell by plain numpy (absolute positions)."""
    col = np.floor((points[:, 0] - PCR[0]) / 1.0).astype(int)
    row = np.floor((points[:, 1] - PCR[1]) / 1.0).astype(int)
    h = kernel // 2
    sel = (np.abs(col - cell_x) <= h) & (np.abs(row - cell_y) <= h)
    p = points[sel].astype(np.float64)
    t = p[:, 6] * scan_period
    vx = np.cov(t, p[:, 0], bias=True)[0, 1] / np.var(t)
    vy = np.cov(t, p[:, 1], bias=True)[0, 1] / np.var(t)
    return len(p), p[:, 5].mean(), vx, vy


def test_trail_velocity_and_doppler_match_an_independent_computation():
    period = 0.1
    pts = trail((10.2, 3.3), (2.0, -4.0), period, v_comp=-1.5)
    out = radar_motion_map(
        [torch.from_numpy(pts)], PCR, 20, 20, scan_period=period, kernel=5, velocity_scale=1.0
    )
    assert out.shape == (1, NUM_MOTION_CHANNELS, 20, 20)
    cx, cy = 10, 13  # the cell of the current position (x 10.2, y 3.3)
    n, v, vx, vy = reference(pts, cx, cy, 5, period)
    assert math.isclose(vx, 2.0, abs_tol=1e-3) and math.isclose(vy, -4.0, abs_tol=1e-3)
    cell = out[0, :, cy, cx]
    assert cell[0].item() == pytest.approx(math.log1p(n))
    assert cell[1].item() == pytest.approx(v) and cell[2].item() == pytest.approx(abs(v))
    assert cell[3].item() == pytest.approx(1.5)
    # radial / tangential split along the cell centre's line of sight
    ux, uy = (
        (cx + 0.5) / math.hypot(cx + 0.5, cy - 10 + 0.5),
        (cy - 10 + 0.5) / math.hypot(cx + 0.5, cy - 10 + 0.5),
    )
    assert cell[4].item() == pytest.approx(vx * ux + vy * uy, abs=1e-3)
    assert cell[5].item() == pytest.approx(abs(vy * ux - vx * uy), abs=1e-3)
    assert cell[6].item() == pytest.approx(math.hypot(vx, vy), abs=1e-3)
    assert cell[7].item() == 1.0
    # velocity_scale divides the velocities, not the count
    scaled = radar_motion_map([torch.from_numpy(pts)], PCR, 20, 20, scan_period=period, kernel=5)
    assert torch.allclose(scaled[0, 1:7], out[0, 1:7] / 5.0, atol=1e-6)
    assert torch.equal(scaled[0, [0, 7]], out[0, [0, 7]])


def test_a_static_object_has_no_trail_and_far_cells_are_empty():
    pts = trail((5.5, -2.5), (0.0, 0.0), 0.077)
    out = radar_motion_map([torch.from_numpy(pts)], PCR, 20, 20)
    cell = out[0, :, 7, 5]
    assert cell[0] > 0 and cell[6].abs() < 1e-4 and cell[1] == 0
    assert not out[0, :, :, 12:].any()  # no point within the window of those cells


def test_empty_none_and_single_scan_clouds_give_zeros_not_errors():
    empty = torch.zeros(0, 7)
    out = radar_motion_map([empty, None], PCR, 4, 6)
    assert out.shape == (2, NUM_MOTION_CHANNELS, 4, 6) and not out.any()
    single = torch.from_numpy(trail((5.5, 0.5), (3.0, 0.0), 0.077, scans=1))
    out = radar_motion_map([single], PCR, 20, 20)
    assert not out[0, 4:7].any()  # one scan: no trail
    assert out[0, 0].any()
    # NaN positions are dropped, not propagated
    bad = single.clone()
    bad[0, 0] = float('nan')
    assert torch.isfinite(radar_motion_map([bad], PCR, 20, 20)).all()


@pytest.mark.parametrize(
    'cloud, kw, match',
    [
        (torch.zeros(5, 4), {}, r'cloud 0 has shape \(5, 4\)'),
        (torch.zeros(5, 7), dict(kernel=4), 'kernel'),
        (torch.zeros(5, 7), dict(scan_period=0.0), 'scan_period'),
    ],
)
def test_bad_input_is_a_clear_error(cloud, kw, match):
    with pytest.raises(ValueError, match=match):
        radar_motion_map([cloud], PCR, 4, 4, **kw)


def test_window_extremes_are_not_diluted_by_the_static_returns_around_an_object():
    """A moving-away object's returns two cells nearer than its centre, road returns all
    around: the window mean shrinks towards 0, the extremes keep the object's Doppler."""
    obj = [[7.5, 0.5, 0.0, 1.0, 0.0, 4.0, 0.0], [7.6, 0.4, 0.0, 1.0, 0.0, 4.2, -1.0]]
    # static road returns in the columns of the centre's window, one row either side
    road = [[x + 0.5, y, -0.7, 1.0, 0.0, 0.0, 0.0] for x in range(7, 12) for y in (-0.5, 1.5)]
    approaching = [[16.5, -6.5, 0.0, 1.0, 0.0, -3.0, 0.0]]
    cloud = torch.tensor(obj + road + approaching)
    plain = radar_motion_map([cloud], PCR, 20, 20, kernel=5, velocity_scale=1.0)
    out = radar_motion_map([cloud], PCR, 20, 20, kernel=5, velocity_scale=1.0, extremes=True)
    assert out.shape == (1, motion_channels(True), 20, 20) == (1, NUM_MOTION_CHANNELS + 3, 20, 20)
    assert torch.equal(out[:, :NUM_MOTION_CHANNELS], plain)
    cell = out[0, :, 10, 9]  # the object's centre, two cells beyond its returns (x 9.5, y 0.5)
    assert cell[1] == pytest.approx(8.2 / 12, abs=1e-5)  # 12 returns, 10 of them static road
    away, toward, magnitude = cell[NUM_MOTION_CHANNELS:].tolist()
    assert away == pytest.approx(4.1, abs=1e-5)  # the cell of both returns: their mean
    assert toward == 0 and magnitude == pytest.approx(4.1, abs=1e-5)
    # the approaching return: the approaching side, 3 m/s, within its own window only
    assert out[0, NUM_MOTION_CHANNELS + 1, 3, 16] == pytest.approx(3.0)
    assert out[0, NUM_MOTION_CHANNELS + 1, 10, 9] == 0
    # in units of velocity_scale as the other velocity channels
    scaled = radar_motion_map([cloud], PCR, 20, 20, kernel=5, velocity_scale=2.0, extremes=True)
    assert torch.allclose(scaled[0, NUM_MOTION_CHANNELS:], out[0, NUM_MOTION_CHANNELS:] / 2)
    assert not radar_motion_map([None], PCR, 4, 4, extremes=True).any()


def test_the_extremes_may_reach_further_than_the_means():
    """extremes_kernel: the means over 3 x 3 cells, the extremes over 7 x 7; the object's
    returns two cells nearer than its centre are outside the means' window and inside the
    extremes'."""
    cloud = torch.tensor([[7.5, 0.5, 0.0, 1.0, 0.0, 4.0, 0.0]])
    out = radar_motion_map(
        [cloud], PCR, 20, 20, kernel=3, velocity_scale=1.0, extremes=True, extremes_kernel=7
    )
    means = radar_motion_map([cloud], PCR, 20, 20, kernel=3, velocity_scale=1.0)
    assert torch.equal(out[:, :NUM_MOTION_CHANNELS], means)
    assert out[0, 1, 10, 9] == 0 and out[0, 0, 10, 9] == 0  # no return in the 3 x 3 window
    assert out[0, NUM_MOTION_CHANNELS, 10, 9] == pytest.approx(4.0)  # the 7 x 7 window's
    assert out[0, NUM_MOTION_CHANNELS, 10, 11] == 0  # four cells away: outside it
    with pytest.raises(ValueError, match='extremes_kernel must be odd'):
        radar_motion_map([cloud], PCR, 20, 20, extremes=True, extremes_kernel=4)


def test_the_doppler_channels_tell_the_grammar_s_motion_classes_apart():
    """On the generator's frames: approaching objects have negative mean Doppler, moving-away
    ones positive; stationary ones none, crossing ones some (their radial share is not 0)."""
    pcr = [0, -25.6, -3, 51.2, 25.6, 2]
    by_motion = {}
    for index in range(40):
        frame = synthesize_frame(index, seed=0, sensor='radar_5frames')
        out = radar_motion_map([torch.from_numpy(frame.points).float()], pcr, 80, 80)
        for obj in frame.objects:
            col = int(obj.center[0] / 51.2 * 80)
            row = int((obj.center[1] + 25.6) / 51.2 * 80)
            if 0 <= col < 80 and 0 <= row < 80 and out[0, 0, row, col] > 0:
                by_motion.setdefault(obj.kinematics.motion, []).append(out[0, :, row, col])
    mean = {m: torch.stack(v).mean(0) for m, v in by_motion.items()}
    assert mean['approaching'][1] < -0.3 and mean['moving_away'][1] > 0.3
    assert mean['stationary'][3] < 0.05 < 0.1 < mean['crossing'][3]


def rigid_returns(center, velocity, spread, n=30, seed=0, noise=0.0):
    """Single-scan returns of a rigid body at ``center`` moving at ``velocity`` (m/s): each
    return's compensated radial velocity is the velocity along its own line of sight."""
    rng = np.random.default_rng(seed)
    xy = np.asarray(center) + rng.uniform(-spread, spread, size=(n, 2))
    unit = xy / np.linalg.norm(xy, axis=1, keepdims=True)
    v = unit @ np.asarray(velocity) + rng.normal(0, noise, n) if noise else unit @ velocity
    pts = np.zeros((n, 7), dtype=np.float32)
    pts[:, :2], pts[:, 2], pts[:, 5] = xy, 0.5, v
    return pts


def test_the_doppler_profile_reads_a_crossing_body_s_tangential_speed_from_one_scan():
    """A body 10 m ahead crossing at 6 m/s: its returns' radial velocities vary with azimuth
    by the tangential speed (m/s per rad); the window's slope finds it, against numpy."""
    pts = rigid_returns((10.5, 0.5), (0.0, 6.0), spread=0.9)
    cloud = [torch.from_numpy(pts)]
    out = radar_motion_map(
        cloud, PCR, 20, 20, kernel=3, velocity_scale=1.0, doppler_profile=True, profile_ridge=1e-9
    )
    assert (
        out.shape
        == (1, motion_channels(False, True), 20, 20)
        == (1, NUM_MOTION_CHANNELS + 2, 20, 20)
    )
    assert torch.equal(
        out[:, :NUM_MOTION_CHANNELS],
        radar_motion_map(cloud, PCR, 20, 20, kernel=3, velocity_scale=1.0),
    )
    spread, tangential = out[0, NUM_MOTION_CHANNELS:, 10, 10].tolist()  # the body's cell
    theta = np.arctan2(pts[:, 1], pts[:, 0]).astype(np.float64)
    v = pts[:, 5].astype(np.float64)
    slope = np.cov(theta, v, bias=True)[0, 1] / np.var(theta)
    assert tangential == pytest.approx(abs(slope), rel=1e-3)
    # the velocity's component across the line of sight at the body's azimuth
    az = math.atan2(0.5, 10.5)
    assert tangential == pytest.approx(6.0 * math.cos(az), rel=0.02)
    assert spread == pytest.approx(v.std(), rel=1e-3)
    # the trail needs scans: one scan gives it none, the profile still reads the speed
    assert out[0, 5, 10, 10] == 0
    # a wider window; the ridge (rad²) shrinks a slope read over little azimuth
    wide = radar_motion_map(
        cloud, PCR, 20, 20, doppler_profile=True, profile_kernel=5, velocity_scale=1.0
    )
    assert wide[0, -1, 10, 10] == pytest.approx(6.0 * math.cos(az), rel=0.05)
    dev = float(((theta - theta.mean()) ** 2).sum())
    shrunk = radar_motion_map(
        cloud, PCR, 20, 20, doppler_profile=True, profile_ridge=dev, velocity_scale=1.0
    )
    assert shrunk[0, -1, 10, 10] == pytest.approx(tangential / 2, rel=1e-3)


def test_the_doppler_profile_tells_a_moving_body_from_a_standing_one():
    """Radial motion gives no slope; a standing body neither slope nor spread; the spread of
    the limbs' and wheels' micro-Doppler does not depend on the direction of motion."""
    radial = rigid_returns(
        (10.5, 0.5), (6.0 * 10.5 / math.hypot(10.5, 0.5), 6.0 * 0.5 / math.hypot(10.5, 0.5)), 0.9
    )
    standing = rigid_returns((10.5, 0.5), (0.0, 0.0), 0.9, noise=0.05, seed=1)
    limbs = rigid_returns((10.5, 0.5), (0.0, 1.2), 0.3, noise=0.4, seed=2)
    cell = {}
    for name, pts in (('radial', radial), ('standing', standing), ('limbs', limbs)):
        out = radar_motion_map(
            [torch.from_numpy(pts)], PCR, 20, 20, doppler_profile=True, velocity_scale=1.0
        )
        cell[name] = out[0, NUM_MOTION_CHANNELS:, 10, 10].tolist()
    assert cell['radial'][1] < 0.2 and cell['standing'][1] < 0.5
    assert cell['standing'][0] < 0.07 < 0.3 < cell['limbs'][0]
    # no returns, or fewer than three, in the window: 0, not NaN
    few = radar_motion_map([torch.from_numpy(radial[:2])], PCR, 20, 20, doppler_profile=True)
    assert torch.isfinite(few).all() and few[0, -1].abs().max() == 0
    assert not radar_motion_map([None], PCR, 4, 4, doppler_profile=True).any()


@pytest.mark.parametrize(
    'kw, match',
    [
        (dict(profile_kernel=2), 'profile_kernel must be odd'),
        (dict(profile_ridge=0.0), 'profile_ridge'),
    ],
)
def test_bad_doppler_profile_options_are_a_clear_error(kw, match):
    with pytest.raises(ValueError, match=match):
        radar_motion_map([torch.zeros(3, 7)], PCR, 4, 4, doppler_profile=True, **kw)
