import numpy as np
import pytest

from scorelm.errors import DataError
from scorelm.recordings import RECORDING_NAMES, FrameSource, recording_spec
from scorelm.simulate import CampaignConfig, SimulatedCampaign, stable_seed

from simulate_helpers import TINY_PROFILE


def _tiny(**kw):
    kw.setdefault("frames_per_recording", 6)
    return CampaignConfig(profile=TINY_PROFILE, max_scatterers=48, **kw)


def test_default_campaign_is_the_papers_nine_recordings_and_a_frame_source():
    c = SimulatedCampaign(_tiny(), seed=0)
    assert c.recordings() == list(RECORDING_NAMES)
    assert isinstance(c, FrameSource)
    for rec in c.recordings():
        infos = c.frame_infos(rec)
        spec = recording_spec(rec)
        assert len(infos) == 6
        assert all(i.fault == int(spec.fault) and i.severity == spec.severity and i.recording == rec for i in infos)
        np.testing.assert_allclose([i.time_s for i in infos], np.arange(6) * 0.3)
        assert all(np.isnan(i.ego_speed_m_s) or 0 <= i.ego_speed_m_s < 2 for i in infos)


def test_same_seed_recording_and_position_give_the_same_frame_in_any_order():
    a = SimulatedCampaign(_tiny(), seed=3)
    b = SimulatedCampaign(_tiny(), seed=3)
    fa = {i: a.read("vibration2", i) for i in (4, 1, 2)}
    fb = {i: b.read("vibration2", i) for i in (1, 2, 4)}
    for i in fa:
        np.testing.assert_array_equal(fa[i], fb[i])
    # a recording's frames do not depend on which other recordings were touched first
    a.read("blockage1", 0)
    np.testing.assert_array_equal(a.read("degradation2", 5), b.read("degradation2", 5))
    assert not np.array_equal(a.read("vibration2", 1), a.read("vibration2", 2))
    c = SimulatedCampaign(_tiny(), seed=4)
    assert not np.array_equal(c.read("vibration2", 1), fa[1])


def test_recordings_draw_their_own_scene_and_seeds_are_stable():
    c = SimulatedCampaign(_tiny(), seed=0)
    assert c.recording_seed("healthy") != c.recording_seed("vibration1")
    assert c.recording_seed("vib1") == c.recording_seed("vibration1") == stable_seed("recording", 0, "vibration1")
    assert stable_seed("recording", 0, "healthy") == stable_seed("recording", 0, "healthy")
    w1, w2 = c.state("healthy").world, c.state("blockage1").world
    assert w1.points.shape != w2.points.shape or not np.allclose(w1.points, w2.points)
    assert c.state("healthy").mount.yaw_rad != c.state("vibration1").mount.yaw_rad


def test_shared_drive_replays_one_drive_and_keeps_the_rest_per_recording():
    from dataclasses import replace

    own = SimulatedCampaign(_tiny(frames_per_recording=60), seed=3)
    shared = SimulatedCampaign(replace(own.config, shared_drive=True), seed=3)
    names = shared.recordings()
    t0 = shared.state(names[0]).track
    for rec in names[1:]:
        t = shared.state(rec).track
        assert np.array_equal(t.speed_m_s, t0.speed_m_s) and np.array_equal(t.position_m, t0.position_m)
        assert np.array_equal(t.stream_m_s, t0.stream_m_s, equal_nan=True)
    assert not np.array_equal(own.state("healthy").track.speed_m_s, own.state("vibration1").track.speed_m_s)
    # the lot's changes, the mounting and the fault are still each recording's own
    assert shared.state("healthy").mount.yaw_rad != shared.state("vibration1").mount.yaw_rad
    assert shared.state("misalignment2").fault.yaw_rad == own.state("misalignment2").fault.yaw_rad
    assert shared.identity() != own.identity()
    assert not np.array_equal(SimulatedCampaign(shared.config, seed=4).state("healthy").track.speed_m_s,
                              t0.speed_m_s)


def test_shared_setup_keeps_one_mount_and_calibration_and_leaves_drive_scene_and_fault_per_recording():
    from dataclasses import replace

    own = SimulatedCampaign(_tiny(frames_per_recording=60), seed=3)
    shared = SimulatedCampaign(replace(own.config, shared_setup=True), seed=3)
    h, v, m = (shared.state(r) for r in ("healthy", "vibration1", "misalignment2"))
    assert h.mount == v.mount and np.array_equal(h.calibration.rx_gain, v.calibration.rx_gain)
    assert np.array_equal(h.calibration.dc_offset, v.calibration.dc_offset)
    assert own.state("healthy").mount != own.state("vibration1").mount
    assert not np.array_equal(own.state("healthy").calibration.rx_gain, own.state("vibration1").calibration.rx_gain)
    # the fault's yaw adds to the one shared mount; drive, scene and fault are the recording's own draws
    assert m.mount.yaw_rad == pytest.approx(h.mount.yaw_rad + own.state("misalignment2").fault.yaw_rad)
    for rec in ("vibration1", "blockage2"):
        a, b = own.state(rec), shared.state(rec)
        assert np.array_equal(a.track.speed_m_s, b.track.speed_m_s) and np.array_equal(a.world.points, b.world.points)
        assert np.array_equal(a.fault.radome_phase, b.fault.radome_phase) and a.fault.vibration_hz == b.fault.vibration_hz
    assert shared.identity() != own.identity()
    assert SimulatedCampaign(shared.config, seed=4).state("healthy").mount != h.mount


def test_nested_placements_make_the_larger_severity_cover_the_smaller_and_change_nothing_else():
    from dataclasses import replace

    base = _tiny()
    for seed in range(6):
        own = SimulatedCampaign(base, seed=seed)
        nest = SimulatedCampaign(replace(base, faults=replace(base.faults, nested_placements=True)), seed=seed)
        b1, b2 = nest.state("blockage1").fault, nest.state("blockage2").fault
        assert np.all(b2.covered_rx >= b1.covered_rx) and np.all(b2.covered_tx >= b1.covered_tx)
        assert set(nest.state("degradation1").fault.foil_rx) <= set(nest.state("degradation2").fault.foil_rx)
        assert nest.identity() != own.identity()
        for rec in ("vibration2", "misalignment1", "healthy"):
            a, b = own.state(rec), nest.state(rec)
            assert a.mount == b.mount and np.array_equal(a.track.speed_m_s, b.track.speed_m_s)
            assert np.array_equal(a.fault.radome_phase, b.fault.radome_phase)
        # the foil's losses are still the recording's own draws (same count of covered receivers)
        f_own, f_nest = own.state("degradation2").fault, nest.state("degradation2").fault
        assert np.array_equal(np.abs(f_own.rx_loss[list(f_own.foil_rx)]), np.abs(f_nest.rx_loss[list(f_nest.foil_rx)]))


def test_fields_added_later_leave_the_archived_identities_unchanged():
    # identities written before ``shared_drive`` existed (e.g. results/paper/antennas/antennas.json)
    assert SimulatedCampaign(CampaignConfig.for_profile("paper"), seed=0).identity() == "simulated:ea9ccab57ee39f39"
    assert SimulatedCampaign(CampaignConfig.for_profile("paper"), seed=3).identity() == "simulated:60326bb52dccb1c2"


def test_recording_subset_and_bad_names_fail_clearly():
    c = SimulatedCampaign(_tiny(recording_names=("healthy", "yaw2")), seed=0)
    assert c.recordings() == ["healthy", "misalignment2"]
    with pytest.raises(DataError, match="not in this campaign"):
        c.read("blockage1", 0)
    with pytest.raises(DataError, match="position"):
        c.read("healthy", 6)
    with pytest.raises(ValueError, match="duplicates"):
        _tiny(recording_names=("healthy", "normal"))


def test_read_with_own_fault_equals_read_and_int16_matches_complex():
    c = SimulatedCampaign(_tiny(), seed=1)
    np.testing.assert_array_equal(c.read_with_fault("misalignment1", 2, "misalignment1"), c.read("misalignment1", 2))
    iq = c.read_int16("blockage2", 2)
    f = c.read("blockage2", 2)
    assert iq.dtype == np.int16 and iq.shape == (*f.shape, 2)
    np.testing.assert_array_equal(iq[..., 0], f.real)
    np.testing.assert_array_equal(iq[..., 1], f.imag)


def test_scatterers_are_the_ground_truth_of_the_frame():
    c = SimulatedCampaign(_tiny(), seed=2)
    sc = c.scatterers("healthy", 3)
    assert 0 < len(sc) <= 48
    assert np.all(sc.range_m < TINY_PROFILE.max_range_m)
    # static scene: at most the ego speed in radial speed (plus slow movers)
    v = c.state("healthy").track.speed_m_s[3]
    static = sc.kind <= 3
    assert np.all(np.abs(sc.velocity_m_s[static]) <= v + 1e-9)


def test_profiles_give_real_shapes():
    ci = CampaignConfig.for_profile("ci")
    assert ci.frames_per_recording == 24
    assert CampaignConfig.for_profile("quick").frames_per_recording == 100
    paper = CampaignConfig.for_profile("paper")
    assert paper.frames_per_recording == 200 and paper.faults.zero_device_frames == 10
    assert paper.frame_interval_s == pytest.approx(0.3)
    frame = SimulatedCampaign(ci, seed=0).read("healthy", 0)
    assert frame.shape == ci.geometry.frame_shape(ci.profile) == (ci.profile.n_loops, ci.profile.n_samples,
                                                                   ci.geometry.n_channels)
    assert frame.dtype == np.complex64
    with pytest.raises(ValueError):
        CampaignConfig.for_profile("huge")


def test_single_chip_geometry_runs_through_the_same_code():
    from scorelm.radar import CascadeGeometry
    g = CascadeGeometry.single_chip(3)
    c = SimulatedCampaign(CampaignConfig(frames_per_recording=4, profile=TINY_PROFILE, geometry=g), seed=0)
    for rec in c.recordings():
        f = c.read(rec, 1)
        assert f.shape == (16, 64, 12) and np.isfinite(f).all()


def test_recording_summary_is_json_ready_ground_truth():
    import json
    c = SimulatedCampaign(_tiny(frames_per_recording=20), seed=0)
    deg = c.recording_summary("degradation2")
    assert deg["fault"] == "degradation" and len(deg["foil_rx"]) == 10 and deg["covered_rx"] == deg["foil_rx"]
    blk = c.recording_summary("blockage2")
    assert len(blk["zero_frames"]) == 10 and blk["zero_device"] in c.config.geometry.device_names
    assert c.recording_summary("misalignment2")["fault_yaw_deg"] == pytest.approx(10.0)
    assert c.recording_summary("vibration1")["vibration_hz"] == 20.0
    json.dumps([c.recording_summary(r) for r in c.recordings()])


def test_ci_campaign_keeps_a_clean_ten_frame_window_in_every_recording():
    camp = SimulatedCampaign(CampaignConfig.for_profile("ci"), seed=0)
    for rec in camp.recordings():
        ok = [i.quality_ok for i in camp.frame_infos(rec)]
        best = run = 0
        for q in ok:
            run = run + 1 if q else 0
            best = max(best, run)
        assert best >= 10, rec
