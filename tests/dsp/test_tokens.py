import numpy as np
import pytest

from scorelm.dsp import FrontEnd, FrontEndConfig
from scorelm.radar import CascadeGeometry, ChirpProfile, TokenLayout

from .conftest import Scatterer, make_frame


def _trajectory(fe: FrontEnd, tokens: np.ndarray, k: int) -> np.ndarray:
    """(L, D) complex self-referenced trajectory of peak k from its token."""
    lay = fe.layout
    q = tokens[k, : lay.temporal_width].reshape(lay.n_loops, lay.seq_width)
    return q[:, 0::2] + 1j * q[:, 1::2]


def _desc(fe: FrontEnd, tokens: np.ndarray, k: int, name: str) -> np.ndarray:
    return tokens[k, fe.layout.temporal_width:][fe.layout.descriptor_slices[name]]


def test_token_layout_is_512_plus_54_in_the_papers_order():
    lay = TokenLayout.for_radar(ChirpProfile(), CascadeGeometry.mmwcas())
    assert (lay.temporal_width, lay.descriptor_width, lay.token_width) == (512, 54, 566)
    assert lay.seq_width == 8
    names = ["range_response", "doppler_response", "rx_phasors", "device_amplitudes", "peak_contrast",
             "device_snr", "legacy_geometry"]
    sl = lay.descriptor_slices
    assert list(sl) == names
    sizes = [sl[n].stop - sl[n].start for n in names]
    assert sizes == [9, 9, 24, 4, 1, 4, 3]
    assert all(sl[a].stop == sl[b].start for a, b in zip(names, names[1:])) and sl[names[-1]].stop == 54
    assert FrontEnd().layout.token_width == 566


def test_rx_spread_adds_one_descriptor_per_device_before_the_legacy_geometry():
    paper = TokenLayout.for_radar(ChirpProfile(), CascadeGeometry.mmwcas())
    lay = TokenLayout.for_radar(ChirpProfile(), CascadeGeometry.mmwcas(), rx_spread=True)
    assert (lay.descriptor_width, lay.token_width, lay.n_rx_spread) == (58, 570, 4)
    sl = lay.descriptor_slices
    assert list(sl)[-2:] == ["rx_spread", "legacy_geometry"] and sl["legacy_geometry"].stop == 58
    assert sl["rx_spread"] == slice(51, 55) and "rx_spread" not in paper.descriptor_slices
    assert {k: v for k, v in sl.items() if k not in ("rx_spread", "legacy_geometry")} == \
        {k: v for k, v in paper.descriptor_slices.items() if k != "legacy_geometry"}


def test_tx_spread_comes_after_the_receiver_spreads_and_before_the_legacy_geometry():
    both = TokenLayout.for_radar(ChirpProfile(), CascadeGeometry.mmwcas(), rx_spread=True, tx_spread=True)
    alone = TokenLayout.for_radar(ChirpProfile(), CascadeGeometry.mmwcas(), tx_spread=True)
    assert (both.descriptor_width, both.token_width, alone.token_width) == (59, 571, 567)
    assert list(both.descriptor_slices)[-3:] == ["rx_spread", "tx_spread", "legacy_geometry"]
    assert both.descriptor_slices["tx_spread"] == slice(55, 56) and alone.descriptor_slices["tx_spread"] == slice(51, 52)


def test_tx_spread_sees_a_loss_over_some_transmitters_but_not_any_receiver_loss(small_profile, mmwcas):
    fe = FrontEnd(small_profile, mmwcas, FrontEndConfig.for_radar(small_profile, tx_spread=True))
    base = make_frame(small_profile, mmwcas, [Scatterer(12, 0, 10.0)], 0.01)
    layer, foil, device = base.copy(), base.copy(), base.copy()
    layer[:, :, [mmwcas.channel(t, rx) for t in (0, 1) for rx in range(mmwcas.n_rx)]] *= 0.1   # TX slots 0, 1: -20 dB
    foil[:, :, [mmwcas.channel(t, rx) for t in range(mmwcas.n_tx) for rx in (1, 2)]] *= 0.1    # some receivers
    device[:, :, mmwcas.device_channels(2)] *= 0.1                                          # a whole device's receivers
    healthy, layered, foiled, dev = (_desc(fe, fe.process(f).tokens, 0, "tx_spread")[0] for f in (base, layer, foil, device))
    assert healthy < 0.1 and foiled < 0.1 and dev < 0.1             # receiver-side losses multiply every slot alike
    assert layered == pytest.approx(20.0, abs=0.1)


def test_rx_spread_sees_a_loss_on_some_receivers_of_a_device_but_not_on_a_whole_device(small_profile, mmwcas):
    fe = FrontEnd(small_profile, mmwcas, FrontEndConfig.for_radar(small_profile, rx_spread=True))
    base = make_frame(small_profile, mmwcas, [Scatterer(12, 0, 10.0)], 0.01)
    foil, layer = base.copy(), base.copy()
    covered = [mmwcas.channel(t, rx) for t in range(mmwcas.n_tx) for rx in (1, 2, 3)]    # RX 1-3 of device 0
    foil[:, :, covered] *= 0.1                                                         # -20 dB amplitude
    layer[:, :, mmwcas.device_channels(1)] *= 0.1                                      # all of device 1
    healthy, foiled, blocked = (_desc(fe, fe.process(f).tokens, 0, "rx_spread") for f in (base, foil, layer))
    assert np.all(healthy < 0.1) and np.all(blocked < 0.1)         # equal receivers, or a loss common to them
    assert foiled[0] == pytest.approx(20.0, abs=0.1) and np.all(foiled[1:] < 0.1)    # sorted: the foiled device first
    fixed = FrontEnd(small_profile, mmwcas, FrontEndConfig.for_radar(small_profile, rx_spread=True, device_order="fixed"))
    moved = base.copy()
    moved[:, :, [mmwcas.channel(t, rx) for t in range(mmwcas.n_tx) for rx in (9, 10)]] *= 0.1   # device 2
    assert _desc(fe, fe.process(moved).tokens, 0, "rx_spread")[0] == pytest.approx(20.0, abs=0.1)
    assert np.argmax(_desc(fixed, fixed.process(moved).tokens, 0, "rx_spread")) == 2


@pytest.mark.parametrize("doppler_bin", [0, 3, -6])
def test_demodulated_single_scatterer_trajectory_is_one(small_frontend, small_profile, mmwcas, doppler_bin):
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, doppler_bin, 10.0, sin_az=0.2, phase=0.7)], 0.01)
    out = small_frontend.process(frame)
    assert out.peaks[0, 1] == 12 - small_frontend.config.range_bin_lo
    assert out.peaks[0, 0] - small_profile.n_loops // 2 == doppler_bin
    q = _trajectory(small_frontend, out.tokens, 0)
    assert q.shape == (small_profile.n_loops, mmwcas.n_devices)
    np.testing.assert_allclose(q, 1.0 + 0j, atol=1e-2)


def test_vibration_gives_the_predicted_trajectory_phase_modulation(small_frontend, small_profile, mmwcas):
    n_l = small_profile.n_loops
    loop_s = small_profile.loop_time_s(mmwcas.n_tx)
    f_vib = 2.0 / (n_l * loop_s)          # two vibration periods per frame, Hz
    beta = 0.5                            # path-phase amplitude 4 pi A / lambda, rad
    mod = lambda l: beta * np.sin(2 * np.pi * f_vib * l * loop_s)
    frame = make_frame(small_profile, mmwcas, [Scatterer(14, 0, 10.0)], 0.001, phase_mod=mod)
    out = small_frontend.process(frame)
    assert out.peaks[0].tolist() == [n_l // 2, 14 - small_frontend.config.range_bin_lo]
    q = _trajectory(small_frontend, out.tokens, 0)
    loops = np.arange(n_l)
    expected = np.exp(1j * mod(loops)) / np.exp(1j * mod(loops)).mean()
    np.testing.assert_allclose(q, expected[:, None] * np.ones((1, mmwcas.n_devices)), atol=2e-3)
    # the mean over an integer number of periods is J0(beta), real: the phase is the modulation itself
    np.testing.assert_allclose(np.angle(q), mod(loops)[:, None] * np.ones((1, mmwcas.n_devices)), atol=2e-3)
    assert np.ptp(np.angle(q[:, 0])) == pytest.approx(2 * beta, abs=0.02)


def test_rx_phasors_and_phase_summary_encode_the_adjacent_receiver_phase(small_frontend, small_profile, mmwcas):
    sin_az = 0.3
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 1, 10.0, sin_az=sin_az)], 0.01)
    out = small_frontend.process(frame)
    ph = _desc(small_frontend, out.tokens, 0, "rx_phasors").reshape(mmwcas.n_devices, mmwcas.rx_per_device - 1, 2)
    np.testing.assert_allclose(ph[..., 0], np.cos(np.pi * sin_az), atol=1e-3)
    np.testing.assert_allclose(ph[..., 1], np.sin(np.pi * sin_az), atol=1e-3)
    g = _desc(small_frontend, out.tokens, 0, "legacy_geometry")
    assert g[1] == pytest.approx(sin_az, abs=1e-3)


def test_strongest_peak_reference_cancels_receiver_calibration_phases_and_keeps_relative_azimuth(small_profile, mmwcas):
    sin_a, sin_b = 0.3, -0.2
    scene = [Scatterer(12, 1, 10.0, sin_az=sin_a), Scatterer(30, -3, 4.0, sin_az=sin_b)]
    frame = make_frame(small_profile, mmwcas, scene, 0.01)
    calib = np.exp(1j * np.random.default_rng(5).uniform(-0.5, 0.5, mmwcas.n_rx))    # a capture's RX phases, rad
    drifted = (frame * calib[mmwcas.channel_rx][None, None, :]).astype(frame.dtype)
    paper = FrontEnd(small_profile, mmwcas, FrontEndConfig.for_radar(small_profile))
    rel = FrontEnd(small_profile, mmwcas, FrontEndConfig.for_radar(small_profile, rx_phase_reference="strongest_peak"))
    shape = (mmwcas.n_devices, mmwcas.rx_per_device - 1, 2)
    before, after = rel.process(frame), rel.process(drifted)
    paper_before, paper_after = paper.process(frame), paper.process(drifted)
    assert before.peaks[:2].tolist() == after.peaks[:2].tolist() and before.mask[:2].all()
    for k in range(2):
        np.testing.assert_allclose(_desc(rel, after.tokens, k, "rx_phasors"), _desc(rel, before.tokens, k, "rx_phasors"),
                                   atol=1e-3)                               # the calibration phases cancel
    np.testing.assert_allclose(_desc(rel, before.tokens, 0, "rx_phasors").reshape(shape), [1, 0] * np.ones(shape),
                               atol=1e-3)                                   # the reference against itself
    ph = _desc(rel, before.tokens, 1, "rx_phasors").reshape(shape)
    np.testing.assert_allclose(ph[..., 0], np.cos(np.pi * (sin_b - sin_a)), atol=2e-3)
    np.testing.assert_allclose(ph[..., 1], np.sin(np.pi * (sin_b - sin_a)), atol=2e-3)
    assert _desc(rel, before.tokens, 1, "legacy_geometry")[1] == pytest.approx(sin_b - sin_a, abs=2e-3)
    moved = np.abs(_desc(paper, paper_after.tokens, 0, "rx_phasors") - _desc(paper, paper_before.tokens, 0, "rx_phasors")).max()
    assert moved > 0.05                                                     # the paper's absolute phasors move
    w = rel.layout.temporal_width
    others = [s for name, s in rel.layout.descriptor_slices.items() if name not in ("rx_phasors", "legacy_geometry")]
    for s in others:
        np.testing.assert_array_equal(before.tokens[:, w:][:, s], paper_before.tokens[:, w:][:, s])


def test_device_amplitudes_and_snrs_are_sorted_and_relative(small_frontend, small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 0, 10.0)], 0.01)
    frame[:, :, mmwcas.device_channels(1)] *= 0.5
    out = small_frontend.process(frame)
    amp = _desc(small_frontend, out.tokens, 0, "device_amplitudes")
    np.testing.assert_allclose(amp, [1, 1, 1, 0.5], atol=1e-3)
    snr = _desc(small_frontend, out.tokens, 0, "device_snr")
    assert np.all(np.diff(snr) <= 1e-6)
    assert snr[0] > 60
    contrast = _desc(small_frontend, out.tokens, 0, "peak_contrast")[0]
    assert np.isfinite(contrast) and contrast > small_frontend.config.threshold_db


def test_fixed_device_order_keeps_the_weak_device_in_its_place_with_the_same_values(small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [Scatterer(12, 0, 10.0)], 0.01)
    frame[:, :, mmwcas.device_channels(1)] *= 0.5
    sorted_fe = FrontEnd(small_profile, mmwcas, FrontEndConfig.for_radar(small_profile))
    fixed_fe = FrontEnd(small_profile, mmwcas, FrontEndConfig.for_radar(small_profile, device_order="fixed"))
    a, b = sorted_fe.process(frame), fixed_fe.process(frame)
    amp = _desc(fixed_fe, b.tokens, 0, "device_amplitudes")
    np.testing.assert_allclose(amp, [1, 0.5, 1, 1], atol=1e-3)                   # device 1 is the weak one
    snr_fixed, snr_sorted = _desc(fixed_fe, b.tokens, 0, "device_snr"), _desc(sorted_fe, a.tokens, 0, "device_snr")
    np.testing.assert_allclose(np.sort(snr_fixed)[::-1], snr_sorted, atol=1e-5)  # a permutation (SNR is scale-free)
    others = [s for name, s in fixed_fe.layout.descriptor_slices.items() if name not in ("device_amplitudes", "device_snr")]
    w = fixed_fe.layout.temporal_width
    for s in others:
        np.testing.assert_array_equal(a.tokens[:, w:][:, s], b.tokens[:, w:][:, s])
    np.testing.assert_array_equal(a.tokens[:, :w], b.tokens[:, :w])


def test_range_and_doppler_responses_are_relative_to_the_peak(small_frontend, small_profile, mmwcas):
    lo = small_frontend.config.range_bin_lo
    n_l = small_profile.n_loops
    # peak at the first kept range bin and the most negative Doppler row; a weaker scatterer one
    # Doppler row "below" it wraps around to the last row
    frame = make_frame(small_profile, mmwcas, [Scatterer(lo, -n_l // 2, 10.0), Scatterer(lo, n_l // 2 - 1, 5.0)],
                       0.001)
    out = small_frontend.process(frame)
    assert out.peaks[0].tolist() == [0, 0]
    rng = _desc(small_frontend, out.tokens, 0, "range_response")
    dop = _desc(small_frontend, out.tokens, 0, "doppler_response")
    floor = small_frontend.config.response_floor_db
    assert rng[4] == 0 and dop[4] == 0
    assert np.all(rng[:4] == floor)                       # outside the kept band
    assert dop[3] == pytest.approx(20 * np.log10(0.5), abs=0.05)   # row -1 wraps to the last row
    assert np.all(rng[5:] <= floor + 1)


def test_half_bin_scatterer_has_a_zero_db_range_neighbour(small_frontend, small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [Scatterer(12.5, 0, 10.0)], 0.001)
    out = small_frontend.process(frame)
    rng = _desc(small_frontend, out.tokens, 0, "range_response")
    assert max(rng[3], rng[5]) == pytest.approx(0.0, abs=0.01)
    assert rng[4] == 0


def test_legacy_mismatch_is_gated_on_ego_speed_availability(small_frontend, small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [Scatterer(10, 0, 10.0, sin_az=0.3), Scatterer(20, 4, 8.0, sin_az=0.3)],
                       0.01)
    gated = small_frontend.process(frame, float("nan"))
    open_ = small_frontend.process(frame, 0.5)
    too_fast = small_frontend.process(frame, 100.0)
    assert gated.mask.sum() == 2
    g_open = _desc(small_frontend, open_.tokens, 1, "legacy_geometry")
    assert g_open[0] == pytest.approx(2 / (small_profile.n_loops / 2))     # |4 - median(0, 4)| / (L/2)
    assert g_open[2] == pytest.approx(abs(g_open[0] - abs(g_open[1])), abs=1e-6)
    assert g_open[2] > 0.05
    for out in (gated, too_fast):
        g = _desc(small_frontend, out.tokens, 1, "legacy_geometry")
        assert g[2] == 0 and g[0] == pytest.approx(g_open[0]) and g[1] == pytest.approx(g_open[1])
    # everything except the gated coordinate is identical
    w = small_frontend.layout.token_width
    np.testing.assert_array_equal(np.delete(gated.tokens, w - 1, axis=1), np.delete(open_.tokens, w - 1, axis=1))


def test_fewer_real_peaks_than_the_budget_are_masked_and_zero_padded(small_frontend, small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [Scatterer(6, 0, 10.0), Scatterer(15, 3, 6.0), Scatterer(25, -4, 3.0)],
                       0.01)
    out = small_frontend.process(frame)
    assert not out.fallback_used
    assert out.mask.tolist() == [True] * 3 + [False] * 13
    assert np.all(out.tokens[3:] == 0) and np.all(out.peaks[3:] == -1)
    assert np.all(np.abs(out.tokens[:3]).sum(axis=1) > 0)
    lo = small_frontend.config.range_bin_lo
    assert out.peaks[:3, 1].tolist() == [6 - lo, 15 - lo, 25 - lo]       # strongest first


def test_flat_noise_frame_uses_the_fallback_and_still_yields_peaks(small_frontend, small_profile, mmwcas):
    frame = make_frame(small_profile, mmwcas, [], noise_std=1.0, seed=3)
    out = small_frontend.process(frame)
    assert out.fallback_used
    assert out.mask.sum() == small_frontend.config.max_peaks
    assert np.all(np.isfinite(out.tokens))
    contrast = out.tokens[:, small_frontend.layout.temporal_width:][:, small_frontend.layout.descriptor_slices["peak_contrast"]]
    assert np.all(contrast <= small_frontend.config.threshold_db)


def test_single_chip_geometry_derives_its_token_width(small_profile):
    for n_tx in (2, 3):
        geo = CascadeGeometry.single_chip(n_tx)
        fe = FrontEnd(small_profile, geo, FrontEndConfig.for_radar(small_profile))
        frame = make_frame(small_profile, geo, [Scatterer(12, 2, 10.0, sin_az=-0.2)], 0.01)
        out = fe.process(frame, 0.3)
        lay = TokenLayout.for_radar(small_profile, geo)
        assert lay.temporal_width == small_profile.n_loops * 2
        assert lay.descriptor_width == 9 + 9 + 2 * 3 + 1 + 1 + 1 + 3
        assert out.tokens.shape == (16, lay.token_width)
        assert out.rd_maps.shape == (1, small_profile.n_loops, fe.n_range_bins)
        assert out.peaks[0].tolist() == [small_profile.n_loops // 2 + 2, 12 - fe.config.range_bin_lo]
        np.testing.assert_allclose(_trajectory(fe, out.tokens, 0), 1.0, atol=1e-2)
        ph = _desc(fe, out.tokens, 0, "rx_phasors").reshape(3, 2)
        np.testing.assert_allclose(ph[:, 1], np.sin(-0.2 * np.pi), atol=1e-3)
    assert FrontEnd(ChirpProfile(), CascadeGeometry.single_chip(3)).layout.token_width == 64 * 2 + 30
