"""Each fault's Rad-R signature, measured with plain numpy FFTs on a faulted frame and its healthy twin
(the same recording's scene, calibration and frame draws rendered without the fault)."""
import numpy as np
import pytest

from scorelm.radar import CascadeGeometry
from scorelm.recordings import Fault
from scorelm.simulate import (FaultConfig, FMCWSynthesizer, LinkBudget, MountState, SceneConfig, WorldScene,
                              draw_fault_state, observe)
from scorelm.simulate.faults import aperture_cover, foil_receivers, nested_foil_receivers

from simulate_helpers import SMALL_PROFILE, rd_map

KEPT = slice(2, 32)     # range bins of the 64-sample profile that hold the scene (about 0.5-7.5 m)


def _chavg(frame):
    return np.abs(rd_map(frame, KEPT)).mean(axis=-1)           # (L, R) channel-averaged magnitude


def _doppler_spread(frame, n_bins=8):
    """Share of energy outside +-1 Doppler bins of the peak, over the n strongest range bins."""
    m = _chavg(frame) ** 2
    out = tot = 0.0
    for r in np.argsort(-m.max(axis=0))[:n_bins]:
        col = m[:, r]
        k = int(np.argmax(col))
        main = col[[(k - 1) % col.size, k, (k + 1) % col.size]].sum()
        out += col.sum() - main
        tot += col.sum()
    return out / tot


@pytest.mark.parametrize("rec", ["vibration1", "vibration2"])
def test_vibration_spreads_doppler(small_campaign, rec):
    ratios = []
    for i in (0, 10, 20):
        faulted = _doppler_spread(small_campaign.read(rec, i))
        healthy = _doppler_spread(small_campaign.read_with_fault(rec, i, "healthy"))
        ratios.append(faulted / max(healthy, 1e-6))
    assert np.median(ratios) > 2.0


def test_vibration_phase_amplitude_is_4pi_a_over_lambda():
    cfg = FaultConfig()
    p = SMALL_PROFILE
    g = CascadeGeometry.mmwcas()
    st = draw_fault_state(Fault.VIBRATION, 2, "vibration2", g, 10, cfg, np.random.default_rng(0))
    from scorelm.simulate.faults import vibration_displacement
    t = FMCWSynthesizer(p, g).chirp_times()
    x = np.stack([vibration_displacement(st, cfg, t, np.random.default_rng(s)) for s in range(50)])
    peak_phase = 4 * np.pi * np.abs(x).max() / p.wavelength_m
    # 0.3 mm stroke (+15 %), harmonic and broadband on top: about 1-2 rad of path phase
    assert 0.8 < peak_phase < 2.5
    # displacement varies within one loop (slots 45 us apart): true chirp times are used
    assert np.abs(np.diff(x[0], axis=1)).max() > 0


@pytest.mark.parametrize("rec", ["blockage1", "blockage2"])
def test_blockage_attenuates_returns_and_raises_the_noise_floor(small_campaign, rec):
    i = next(info.index for info in small_campaign.frame_infos(rec) if info.quality_ok)
    faulted = _chavg(small_campaign.read(rec, i))
    healthy = _chavg(small_campaign.read_with_fault(rec, i, "healthy"))
    peak_drop = 20 * np.log10(healthy.max() / faulted.max())
    floor_rise = 20 * np.log10(np.percentile(faulted, 5) / np.percentile(healthy, 5))
    assert peak_drop > 1.5
    expected_rise = FaultConfig().blockage_noise_rise_db[int(rec[-1]) - 1]
    assert floor_rise == pytest.approx(expected_rise, abs=1.5)


def test_blockage_covers_a_contiguous_edge_strip_of_the_aperture():
    g = CascadeGeometry.mmwcas()
    for frac in (0.3, 0.6):
        for left in (True, False):
            tx, rx = aperture_cover(g, frac, left)
            pos = np.asarray(g.rx_az, float)
            if left:
                assert pos[rx].max() < pos[~rx].min()
            else:
                assert pos[rx].min() > pos[~rx].max()
            assert tx.sum() < tx.size and 0 < rx.sum() < rx.size
    # more cover, more covered antennas
    n_cov = lambda frac, left: sum(m.sum() for m in aperture_cover(g, frac, left))  # noqa: E731
    assert n_cov(0.6, True) > n_cov(0.3, True) and n_cov(0.6, False) > n_cov(0.3, False)


def test_blockage_reflection_lands_in_the_first_range_bins(small_campaign):
    f = small_campaign.read("blockage2", 1)
    h = small_campaign.read_with_fault("blockage2", 1, "healthy")
    prof = lambda x: np.abs(np.fft.fft(x - x.mean(axis=1, keepdims=True), axis=1)).mean(axis=(0, 2))  # noqa: E731
    # the static layer reflection adds energy in bins 0-1 (the ADC-mean removal takes out only DC)
    assert prof(f)[1] > 2 * prof(h)[1]


@pytest.mark.parametrize("rec,n_rx", [("degradation1", 6), ("degradation2", 10)])
def test_degradation_drops_covered_rx_by_tens_of_db_and_keeps_the_main_peak(small_campaign, rec, n_rx):
    g = small_campaign.config.geometry
    st = small_campaign.state(rec).fault
    assert len(st.foil_rx) == n_rx
    i = 3
    fr, hr = rd_map(small_campaign.read(rec, i), KEPT), rd_map(small_campaign.read_with_fault(rec, i, "healthy"), KEPT)
    fm, hm = np.abs(fr).mean(-1), np.abs(hr).mean(-1)
    k = np.unravel_index(hm.argmax(), hm.shape)
    assert np.unravel_index(fm.argmax(), fm.shape) == k                       # strongest peak stays put
    assert 20 * np.log10(fm.max() / np.percentile(fm, 5)) > 12                 # and is detectable
    p_f = (np.abs(fr[k]) ** 2).reshape(g.n_tx, g.n_rx).mean(0)
    p_h = (np.abs(hr[k]) ** 2).reshape(g.n_tx, g.n_rx).mean(0)
    drop = 10 * np.log10(p_h / p_f)
    covered = np.zeros(g.n_rx, bool)
    covered[list(st.foil_rx)] = True
    assert drop[covered].min() > 15
    assert np.abs(drop[~covered]).max() < 1.0


def test_foil_receivers_are_deterministic_and_adjacent_in_the_aperture():
    g = CascadeGeometry.mmwcas()
    a = foil_receivers(g, 6, np.random.default_rng(5))
    assert a == foil_receivers(g, 6, np.random.default_rng(5))
    order = list(np.argsort(np.asarray(g.rx_az, float), kind="stable"))
    ranks = sorted(order.index(r) for r in a)
    assert ranks == list(range(ranks[0], ranks[0] + 6))


def test_nested_foils_lie_inside_each_other_and_stay_adjacent_for_every_draw():
    g = CascadeGeometry.mmwcas()
    order = list(np.argsort(np.asarray(g.rx_az, float), kind="stable"))
    starts = set()
    for seed in range(40):
        small, large = (nested_foil_receivers(g, (6, 10), sev, np.random.default_rng(seed)) for sev in (1, 2))
        assert len(small) == 6 and len(large) == 10 and set(small) <= set(large)
        for strip in (small, large):
            ranks = sorted(order.index(r) for r in strip)
            assert ranks == list(range(ranks[0], ranks[0] + len(strip)))
        starts.add(min(order.index(r) for r in small))
    assert len(starts) > 3                        # the inner strip still moves inside the outer one
    # the order of the counts does not matter: severity 1 may be the larger foil
    assert nested_foil_receivers(g, (10, 6), 2, np.random.default_rng(1)) == \
        nested_foil_receivers(g, (6, 10), 1, np.random.default_rng(1))


def test_nesting_without_the_placement_generator_is_refused():
    g = CascadeGeometry.mmwcas()
    with pytest.raises(ValueError, match="placement generator"):
        draw_fault_state(Fault.DEGRADATION, 1, "degradation1", g, 10, FaultConfig(nested_placements=True),
                         np.random.default_rng(0))


def test_misalignment_shifts_azimuth_but_not_doppler_of_a_static_scatterer(chip):
    """Yawed boresight: the angle-FFT peak of a static point moves by ~yaw, its Doppler does not."""
    p = SMALL_PROFILE
    link = LinkBudget(hpf_corners_hz=())
    cfg = SceneConfig(scintillation_db=0.0)
    synth = FMCWSynthesizer(p, chip, link)
    world = WorldScene.from_points([[5.0, 2.0, 0.5]], 10.0)
    v_ego = 1.0
    theta_v = np.arctan2(2.0, 5.0)
    results = {}
    for yaw_deg in (0.0, 10.0):
        mount = MountState(yaw_rad=np.deg2rad(yaw_deg), pitch_rad=0.0, height_m=0.5)
        sc = observe(world, 0.0, v_ego, 0.0, mount, p, link, cfg)
        assert sc.velocity_m_s[0] == pytest.approx(-v_ego * np.cos(theta_v), rel=1e-9)
        frame = synth.clean_frame(sc)
        cube = rd_map(frame)
        power = (np.abs(cube) ** 2).sum(-1)
        d, r = np.unravel_index(power.argmax(), power.shape)
        # compensate the TDM slot phase of the (known) Doppler, then an 8-element angle FFT
        f_d = 2 * sc.velocity_m_s[0] / p.wavelength_m
        snap = cube[d, r] * np.exp(-1j * 2 * np.pi * f_d * p.slot_time_s * chip.channel_slot)
        order = np.argsort(chip.virtual_positions[:, 0])
        spec = np.abs(np.fft.fftshift(np.fft.fft(snap[order], 4096)))
        u = (np.argmax(spec) - 2048) / 4096 * 2 / synth.rho         # sin(az) (array phase pi rho p sin az)
        results[yaw_deg] = (d, np.rad2deg(np.arcsin(u)))
    assert results[0.0][0] == results[10.0][0]                       # same Doppler bin
    assert results[0.0][1] == pytest.approx(np.rad2deg(theta_v), abs=1.5)
    assert results[0.0][1] - results[10.0][1] == pytest.approx(10.0, abs=1.5)


def test_misalignment_keeps_the_rd_map_almost_unchanged(small_campaign):
    i = 5
    for rec in ("misalignment1", "misalignment2"):
        faulted = 20 * np.log10(_chavg(small_campaign.read(rec, i)))
        healthy = 20 * np.log10(_chavg(small_campaign.read_with_fault(rec, i, "healthy")))
        assert np.corrcoef(faulted.ravel(), healthy.ravel())[0, 1] > 0.9


def test_misaligned_static_points_follow_vehicle_frame_doppler(small_campaign):
    """Ground truth: radial speed of static points is -v cos(theta_vehicle) = -v cos(az_measured + yaw)."""
    rec = "misalignment2"
    st = small_campaign.state(rec)
    i = int(np.argmax(st.track.speed_m_s))
    v = st.track.speed_m_s[i]
    assert v > 0.2
    sc = small_campaign.scatterers(rec, i)
    static = sc.kind <= 3
    pred_vehicle = -v * np.cos(sc.azimuth_rad + st.mount.yaw_rad) * np.cos(sc.elevation_rad)
    pred_radar = -v * np.cos(sc.azimuth_rad) * np.cos(sc.elevation_rad)
    err_vehicle = np.abs(sc.velocity_m_s[static] - pred_vehicle[static]).mean()
    err_radar = np.abs(sc.velocity_m_s[static] - pred_radar[static]).mean()
    assert err_vehicle < 0.01 * v and err_radar > 3 * err_vehicle


def test_all_zero_device_run_has_exactly_ten_frames(small_campaign):
    cfg = small_campaign.config
    g = cfg.geometry
    rec = cfg.faults.zero_device_recording
    assert rec in ("blockage1", "blockage2")
    bad = [info.index for info in small_campaign.frame_infos(rec) if not info.quality_ok]
    assert len(bad) == 10 and bad == list(range(bad[0], bad[0] + 10))
    dev = small_campaign.state(rec).fault.zero_device
    frame = small_campaign.read(rec, bad[3])
    chans = g.device_channels(dev)
    assert np.all(frame[:, :, chans] == 0)
    others = np.setdiff1d(np.arange(g.n_channels), chans)
    assert np.all(np.abs(frame[:, :, others]).max(axis=(0, 1)) > 0)
    ok = small_campaign.read(rec, bad[-1] + 1 if bad[-1] + 1 < cfg.frames_per_recording else bad[0] - 1)
    assert np.abs(ok[:, :, chans]).max() > 0
    for other in small_campaign.recordings():
        if other != rec:
            assert all(info.quality_ok for info in small_campaign.frame_infos(other))
