import numpy as np
import pytest

from scorelm.radar import CascadeGeometry, ChirpProfile
from scorelm.simulate import (FMCWSynthesizer, LinkBudget, NearFieldReturn, Scatterers, add_noise_and_quantize,
                              gaussian_noise_fast, synthesize_reference)

from simulate_helpers import SMALL_PROFILE, TINY_PROFILE, rd_map

NO_HPF = LinkBudget(hpf_corners_hz=())


def _one(range_m, v=0.0, az=0.0, el=0.0, amp=100.0):
    return Scatterers([range_m], [v], [az], [el], [amp])


def test_single_scatterer_lands_on_its_range_bin():
    p = SMALL_PROFILE
    synth = FMCWSynthesizer(p, CascadeGeometry.mmwcas(), NO_HPF)
    for b in (9, 23, 40):
        frame = synth.clean_frame(_one(b * p.range_resolution_m))
        spec = np.abs(np.fft.fft(frame, axis=1)).mean(axis=(0, 2))
        assert int(np.argmax(spec)) == b
        # on an exact bin the tone is orthogonal to the other bins
        assert spec[b] > 1e3 * np.delete(spec, b).max()


def test_beat_frequency_matches_the_profile():
    p = SMALL_PROFILE
    synth = FMCWSynthesizer(p, CascadeGeometry.single_chip(2), NO_HPF)
    r = 4.321
    frame = synth.clean_frame(_one(r))
    x = frame[0, :, 0].astype(complex)
    dphi = np.angle(np.sum(x[1:] * np.conj(x[:-1])))
    f_est = dphi / (2 * np.pi) * p.sample_rate_hz
    assert f_est == pytest.approx(p.beat_frequency_hz(r), rel=1e-4)
    # fixed range phase at the ADC-window centre: 4 pi R / lambda
    t_mid = 0.5 * p.n_samples / p.sample_rate_hz
    n = np.arange(p.n_samples)
    demod = x * np.exp(-1j * 2 * np.pi * p.beat_frequency_hz(r) * (n / p.sample_rate_hz - t_mid))
    expected = np.exp(1j * 4 * np.pi * r / p.wavelength_m)
    assert abs(np.angle(demod.mean() / 100.0 / expected)) < 1e-3


def test_single_scatterer_lands_on_its_doppler_bin():
    p = SMALL_PROFILE
    g = CascadeGeometry.mmwcas()
    synth = FMCWSynthesizer(p, g, NO_HPF)
    dv = p.speed_resolution_m_s(g.n_tx)
    for k in (-7, 3, 12):
        frame = synth.clean_frame(_one(20 * p.range_resolution_m, v=k * dv))
        rd = np.abs(rd_map(frame, slice(20, 21)))[:, 0, :].mean(axis=1)
        assert int(np.argmax(rd)) - p.n_loops // 2 == k     # positive speed (receding) -> positive Doppler bin


def test_tdm_slot_timing_advances_phase_between_slots():
    p = TINY_PROFILE
    g = CascadeGeometry.mmwcas()
    synth = FMCWSynthesizer(p, g, NO_HPF)
    v = 1.1
    frame = synth.clean_frame(_one(3.0, v=v))            # on boresight: no array phase
    f_d = 2 * v / p.wavelength_m
    for slot in (1, 5, 11):
        ratio = frame[:, 10, g.channel(slot, 0)] / frame[:, 10, g.channel(0, 0)]
        expected = 2 * np.pi * f_d * slot * p.slot_time_s
        got = np.angle(ratio.mean())
        assert abs(np.angle(np.exp(1j * (got - expected)))) < 1e-3
    # and from loop to loop by 2 pi f_d loop_time
    step = np.angle(np.mean(frame[1:, 10, 0] * np.conj(frame[:-1, 10, 0])))
    assert step == pytest.approx(np.angle(np.exp(1j * 2 * np.pi * f_d * p.loop_time_s(g.n_tx))), abs=1e-3)


def test_fast_frame_agrees_with_reference_twin(chip):
    p = TINY_PROFILE
    rng = np.random.default_rng(0)
    for g in (chip, CascadeGeometry.mmwcas()):
        synth = FMCWSynthesizer(p, g)
        k = 7
        sc = Scatterers(rng.uniform(0.5, 14, k), rng.uniform(-1.5, 1.5, k), rng.uniform(-1, 1, k),
                        rng.uniform(-0.2, 0.2, k), rng.uniform(10, 300, k) * np.exp(1j * rng.uniform(-3, 3, k)),
                        mount_fixed=np.arange(k) == 0)
        gain = rng.uniform(0.5, 1.5, g.n_channels) * np.exp(1j * rng.uniform(-3, 3, g.n_channels))
        disp = 3e-4 * np.sin(2 * np.pi * 40 * synth.chirp_times() + 0.3)
        near = [NearFieldReturn(0.03, 500 * np.exp(1j * rng.uniform(-3, 3, g.n_channels)))]
        fast = synth.clean_frame(sc, gain, disp, near)
        ref = synthesize_reference(synth, sc, gain, disp, near)
        assert fast.shape == g.frame_shape(p) and fast.dtype == np.complex64
        np.testing.assert_allclose(fast, ref, atol=1e-3 * np.abs(ref).max())


def test_amplitude_follows_radar_equation():
    link = LinkBudget()
    p = SMALL_PROFILE
    a1 = link.amplitude_counts(p, 2.0, 1.0)
    assert link.amplitude_counts(p, 4.0, 1.0) == pytest.approx(a1 / 4)          # 1/R^2 in amplitude
    assert link.amplitude_counts(p, 2.0, 4.0) == pytest.approx(a1 * 2)          # sqrt(RCS)
    # documented reference: 1 m^2 at 5 m on boresight is ~13 dB per-sample SNR, ~50 counts
    snr_db = 20 * np.log10(link.amplitude_counts(p, 5.0, 1.0) / (np.sqrt(2) * link.noise_std_counts))
    assert 10 < snr_db < 16
    # kTBF over the 8 MHz complex bandwidth with 15 dB NF is -90 dBm
    assert 10 * np.log10(link.noise_power_w(ChirpProfile()) * 1e3) == pytest.approx(-90.0, abs=0.1)
    assert link.pattern_amplitude(np.deg2rad(60), 0.0) == pytest.approx(0.25)


def test_noise_std_in_counts_matches_link_budget():
    p = TINY_PROFILE
    g = CascadeGeometry.single_chip(3)
    rng = np.random.default_rng(1)
    f = add_noise_and_quantize(np.zeros(g.frame_shape(p), np.complex64), 8.0, rng)
    # rounding adds 1/12 LSB^2 of variance per component
    assert np.std(f.real) == pytest.approx(np.sqrt(64 + 1 / 12), rel=0.03)
    assert np.std(f.imag) == pytest.approx(np.sqrt(64 + 1 / 12), rel=0.03)
    assert np.all(f.real == np.rint(f.real))


def test_fast_noise_agrees_with_exact_gaussian_twin():
    rng = np.random.default_rng(2)
    n = 400_000
    fast = gaussian_noise_fast(rng, n).astype(float)
    exact = rng.standard_normal(n)
    assert abs(fast.mean()) < 0.01 and fast.std() == pytest.approx(1.0, rel=0.01)
    for q in (0.05, 0.25, 0.5, 0.75, 0.95):
        assert np.quantile(fast, q) == pytest.approx(np.quantile(exact, q), abs=0.03)
    # after a range-Doppler FFT both give the same Rayleigh noise floor
    shape = (16, 64, 8)
    z = np.zeros(shape, np.complex64)
    a = np.abs(rd_map(add_noise_and_quantize(z.copy(), 8.0, np.random.default_rng(3))))
    b = np.abs(rd_map(add_noise_and_quantize(z.copy(), 8.0, np.random.default_rng(3), exact_noise=True)))
    assert np.median(a) == pytest.approx(np.median(b), rel=0.03)
    assert np.percentile(a, 99.9) == pytest.approx(np.percentile(b, 99.9), rel=0.1)


def test_int16_quantisation_clips_at_full_scale(chip):
    p = TINY_PROFILE
    synth = FMCWSynthesizer(p, chip, NO_HPF)
    frame = synth.clean_frame(_one(2.0, amp=1e6))
    iq = add_noise_and_quantize(frame.copy(), 8.0, np.random.default_rng(0), as_int16=True)
    assert iq.dtype == np.int16 and iq.shape == (*frame.shape, 2)
    assert iq.max() == 32767 and iq.min() == -32768
    c = add_noise_and_quantize(frame.copy(), 8.0, np.random.default_rng(0))
    assert c.dtype == np.complex64
    np.testing.assert_array_equal(c.real, iq[..., 0]) ; np.testing.assert_array_equal(c.imag, iq[..., 1])
    assert np.abs(c.real).max() <= 32768


def test_near_field_return_sits_in_range_bin_zero_and_is_attenuated_by_the_if_high_pass(chip):
    p = SMALL_PROFILE
    amp = np.full(chip.n_channels, 1000.0 + 0j)
    with_hpf = FMCWSynthesizer(p, chip).clean_frame(Scatterers(np.zeros(0), 0, 0, 0, 0), near_field=[NearFieldReturn(0.03, amp)])
    spec = np.abs(np.fft.fft(with_hpf, axis=1)).mean(axis=(0, 2))
    assert int(np.argmax(spec)) in (0, 1)
    assert np.abs(with_hpf).max() < 1000 * 10 ** (-30 / 20)       # 16 kHz beat vs 175/350 kHz corners: > 30 dB down


def test_fused_noise_adc_kernel_equals_numpy_twin():
    rng = np.random.default_rng(0)
    shape = (8, 64, 12)
    frame = (rng.normal(0, 3000, shape) + 1j * rng.normal(0, 3000, shape)).astype(np.complex64)
    frame[0, 0, 0] = 40000 - 40000j                                   # clips both ways
    std = rng.uniform(5, 10, shape[2])
    dc = rng.normal(0, 3, shape[2]) + 1j * rng.normal(0, 3, shape[2])
    fused = add_noise_and_quantize(frame.copy(), std, np.random.default_rng(5), dc, fused=True)
    plain = add_noise_and_quantize(frame.copy(), std, np.random.default_rng(5), dc, fused=False)
    np.testing.assert_array_equal(fused, plain)
    assert fused[0, 0, 0] == 32767 - 32768j
