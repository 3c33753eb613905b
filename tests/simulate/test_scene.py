import numpy as np
import pytest

from scorelm.radar import ChirpProfile
from scorelm.simulate import KIND, LinkBudget, MountState, SceneConfig, WorldScene, draw_ego_track, observe, to_radar_frame
from scorelm.simulate.scene import draw_board_calibration, draw_calibration_drift, draw_world

PROFILE = ChirpProfile()


def test_static_point_radial_speed_is_minus_v_cos_vehicle_azimuth():
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(1, 10, 30), rng.uniform(-5, 5, 30), np.full(30, 0.5)])
    world = WorldScene.from_points(pts, 1.0)
    v = 1.2
    for yaw in (0.0, np.deg2rad(10)):
        sc = observe(world, 0.0, v, 0.0, MountState(yaw, 0.0, 0.5), PROFILE, LinkBudget(), SceneConfig(fov_deg=89))
        # points at radar height: elevation 0, so radial speed = -v cos(theta_vehicle) = -v cos(az + yaw)
        np.testing.assert_allclose(sc.velocity_m_s, -v * np.cos(sc.azimuth_rad + yaw), atol=1e-9)


def test_yaw_rotates_measured_azimuth_by_minus_yaw():
    rel = np.array([[4.0, 1.0, 0.0], [3.0, -2.0, 0.0]])
    r0, az0, el0 = to_radar_frame(rel, MountState(0.0, 0.0))
    r1, az1, _ = to_radar_frame(rel, MountState(np.deg2rad(5), 0.0))
    np.testing.assert_allclose(r0, r1)
    np.testing.assert_allclose(az1, az0 - np.deg2rad(5))
    np.testing.assert_allclose(az0, np.arctan2(rel[:, 1], rel[:, 0]))


def test_ego_track_is_slow_nonnegative_and_integrates_speed():
    cfg = SceneConfig()
    for seed in range(5):
        tr = draw_ego_track(cfg, 200, 0.3, np.random.default_rng(seed))
        assert tr.speed_m_s.min() >= 0 and tr.speed_m_s.max() < 1.5
        np.testing.assert_allclose(tr.time_s, np.arange(200) * 0.3)
        assert np.all(np.diff(tr.position_m) >= 0)
        assert tr.position_m[-1] == pytest.approx(np.trapezoid(tr.speed_m_s, tr.time_s), rel=0.05, abs=0.5)
        ok = np.isfinite(tr.stream_m_s)
        assert np.all(np.abs(tr.stream_m_s[ok] - tr.speed_m_s[ok]) < 0.3)


def test_speed_stream_is_sometimes_unavailable():
    cfg = SceneConfig()
    avail = [np.isfinite(draw_ego_track(cfg, 20, 0.3, np.random.default_rng(s)).stream_m_s).any() for s in range(40)]
    assert 0 < sum(avail) < 40


def test_world_has_cars_poles_walls_and_ground_clutter_and_stays_in_view():
    cfg = SceneConfig(wall_prob=1.0)
    rng = np.random.default_rng(3)
    tr = draw_ego_track(cfg, 100, 0.3, rng)
    world = draw_world(cfg, tr, rng)
    kinds = set(np.unique(world.kind).tolist())
    assert {KIND["car"], KIND["pole"], KIND["wall"], KIND["ground"]} <= kinds
    cars = world.points[world.kind == KIND["car"]]
    assert np.abs(cars[:, 1]).min() >= cfg.aisle_half_width_m[0]              # parked outside the aisle
    sc = observe(world, tr.position_m[50], tr.speed_m_s[50], tr.time_s[50], MountState(), PROFILE, LinkBudget(), cfg)
    assert len(sc) > 20
    assert sc.range_m.max() <= PROFILE.max_range_m and sc.range_m.min() >= cfg.min_range_m
    assert np.abs(sc.azimuth_rad).max() <= np.deg2rad(60) + 1e-12
    # ground clutter is weak against cars
    assert np.median(world.rcs_m2[world.kind == KIND["ground"]]) < 0.01 * np.median(world.rcs_m2[world.kind == KIND["car"]])


def test_max_scatterers_keeps_the_strongest():
    cfg = SceneConfig()
    rng = np.random.default_rng(4)
    tr = draw_ego_track(cfg, 20, 0.3, rng)
    world = draw_world(cfg, tr, rng)
    full = observe(world, 0.0, 0.0, 0.0, MountState(), PROFILE, LinkBudget(), cfg)
    cut = observe(world, 0.0, 0.0, 0.0, MountState(), PROFILE, LinkBudget(), cfg, max_scatterers=10)
    assert len(cut) == 10
    assert np.abs(cut.amplitude).min() >= np.sort(np.abs(full.amplitude))[-10] - 1e-9


def test_recording_calibration_drifts_around_the_shared_board_state():
    from scorelm.radar import CascadeGeometry
    g = CascadeGeometry.mmwcas()
    board = draw_board_calibration(g, np.random.default_rng(0))
    a = draw_calibration_drift(board, g, np.random.default_rng(1))
    b = draw_calibration_drift(board, g, np.random.default_rng(2))
    ratio = a.channel_gain(g) / b.channel_gain(g)
    assert not np.allclose(ratio, 1.0)                                       # each recording its own state
    assert np.abs(20 * np.log10(np.abs(ratio))).max() < 4.0                  # ... but small drift, dB
    assert np.abs(np.angle(ratio)).max() < np.deg2rad(90)
