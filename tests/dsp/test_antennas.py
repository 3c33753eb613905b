"""The per-antenna evidence channel on point-scatterer frames with known receiver and transmitter losses."""
import numpy as np
import pytest

from scorelm.dsp import FrontEndConfig
from scorelm.dsp.antennas import (AntennaReference, antenna_levels, antenna_levels_ref, describe, hann_power,
                                  hann_power_ref, scene_offset)
from scorelm.dsp.frontend import FrontEnd
from scorelm.dsp.spectra import range_fft
from scorelm.errors import DataError

from .conftest import Scatterer, make_frame

SCENE = [Scatterer(10, 2, 40.0, 0.1), Scatterer(17, -3, 25.0, -0.3), Scatterer(25, 5, 15.0, 0.5)]


def _frames(profile, geometry, n, seed0=0, rx_loss_db=None, tx_loss_db=None, scale=1.0):
    """n noisy frames of SCENE; rx_loss_db / tx_loss_db: {0-based antenna: one-way loss dB} on the channels."""
    out = []
    rx_of, slot_of = geometry.channel_rx, geometry.channel_slot
    for i in range(n):
        f = make_frame(profile, geometry, SCENE, noise_std=1.0, seed=seed0 + i).astype(np.complex128) * scale
        for k, db in (rx_loss_db or {}).items():
            f[:, :, rx_of == k] *= 10 ** (-db / 20)
        for k, db in (tx_loss_db or {}).items():
            f[:, :, slot_of == k] *= 10 ** (-db / 20)
        out.append(f.astype(np.complex64))
    return out


def _levels(frames, profile, geometry):
    cfg = FrontEndConfig.for_radar(profile)
    return np.array([antenna_levels(f, geometry=geometry, config=cfg) for f in frames])


@pytest.fixture(scope="module")
def reference(small_profile, mmwcas):
    return AntennaReference.fit(_levels(_frames(small_profile, mmwcas, 6), small_profile, mmwcas))


def test_foil_like_losses_are_flagged_on_exactly_the_covered_receivers(reference, small_profile, mmwcas):
    lv = _levels(_frames(small_profile, mmwcas, 5, seed0=100, rx_loss_db={2: 20.0, 6: 25.0}), small_profile, mmwcas)
    ev = reference.window_evidence(lv)
    assert ev["attenuated_rx"] == [7, 3]                   # 1-based, strongest deficit first
    assert ev["deficit_rx_db"][6] == pytest.approx(25.0, abs=1.0) and ev["deficit_rx_db"][2] == pytest.approx(20.0, abs=1.0)
    assert ev["attenuated_tx"] == []


def test_healthy_frames_flag_nothing_and_a_louder_scene_is_not_a_receiver_fault(reference, small_profile, mmwcas):
    for scale in (1.0, 10.0, 0.3):
        lv = _levels(_frames(small_profile, mmwcas, 5, seed0=200, scale=scale), small_profile, mmwcas)
        ev = reference.window_evidence(lv)
        assert ev["attenuated_rx"] == ev["attenuated_tx"] == []
        assert max(abs(d) for d in ev["deficit_rx_db"] + ev["deficit_tx_db"]) < 1.0


def test_a_transmit_side_loss_flags_its_transmitters_and_no_receiver(reference, small_profile, mmwcas):
    # slots 0..2 fire physical TX 12, 11, 10 (the MMWCAS order)
    lv = _levels(_frames(small_profile, mmwcas, 5, seed0=300, tx_loss_db={0: 10.0, 1: 10.0, 2: 10.0}),
                 small_profile, mmwcas)
    ev = reference.window_evidence(lv)
    assert ev["attenuated_rx"] == [] and sorted(ev["attenuated_tx"]) == [10, 11, 12]
    assert ev["deficit_tx_db"][11] == pytest.approx(10.0, abs=1.0)


def test_a_receive_side_loss_flags_no_transmitter(reference, small_profile, mmwcas):
    lv = _levels(_frames(small_profile, mmwcas, 5, seed0=350, rx_loss_db={k: 15.0 for k in range(6)}),
                 small_profile, mmwcas)
    ev = reference.window_evidence(lv)
    assert sorted(ev["attenuated_rx"]) == [1, 2, 3, 4, 5, 6] and ev["attenuated_tx"] == []


def test_a_loss_below_the_half_power_threshold_is_not_flagged_and_one_above_is(reference, small_profile, mmwcas):
    lv = _levels(_frames(small_profile, mmwcas, 5, seed0=400, rx_loss_db={4: 1.5, 12: 6.0}), small_profile, mmwcas)
    assert reference.window_evidence(lv)["attenuated_rx"] == [13]


def test_the_scene_offset_holds_while_a_single_antenna_of_a_side_is_clear(reference, small_profile, mmwcas):
    covered = {k: 20.0 for k in range(15)}                  # 15 of 16 receivers under foil, RX 16 clear
    lv = _levels(_frames(small_profile, mmwcas, 5, seed0=500, rx_loss_db=covered), small_profile, mmwcas)
    ev = reference.window_evidence(lv)
    assert sorted(ev["attenuated_rx"]) == list(range(1, 16)) and ev["attenuated_tx"] == []
    assert ev["deficit_rx_db"][15] < 1.0
    # 11 of 12 transmitters behind a layer (slot 11 fires physical TX 1, the clear one)
    lv = _levels(_frames(small_profile, mmwcas, 5, seed0=550, tx_loss_db={s: 8.0 for s in range(11)}),
                 small_profile, mmwcas)
    ev = reference.window_evidence(lv)
    assert sorted(ev["attenuated_tx"]) == list(range(2, 13)) and ev["attenuated_rx"] == []


def test_the_scene_offset_is_the_median_of_the_antennas_within_the_threshold_of_the_least_attenuated():
    covered = np.array([[0.2, -0.2, 0.0] + [9.0] * 13])          # 13 of 16 under a layer, 3 clear
    assert scene_offset(covered)[0, 0] == pytest.approx(0.0)
    scatter = np.random.default_rng(0).normal(0.0, 0.3, (2000, 16))   # healthy scatter, sigma 0.3 dB
    offset = scene_offset(scatter)[:, 0]
    assert abs(offset.mean()) < 0.05                              # unbiased, where the minimum sits ~0.5 dB low
    assert scatter.min(axis=1).mean() < -0.4


def test_a_strong_radome_reflection_does_not_fill_in_the_loss_of_the_antennas_it_covers(mmwcas):
    from scorelm.radar import ChirpProfile

    profile = ChirpProfile(n_samples=256, n_loops=16)       # the cascade's 256 samples: kept bins 8..127
    cfg = FrontEndConfig.for_radar(profile)
    scene = [Scatterer(40, 2, 40.0, 0.1), Scatterer(68, -3, 25.0, -0.3), Scatterer(100, 5, 15.0, 0.5)]
    covered = np.isin(mmwcas.channel_rx, [2, 6])
    rng = np.random.default_rng(5)

    def frames(n, fault):
        out = []
        for i in range(n):
            f = make_frame(profile, mmwcas, scene, noise_std=1.0, seed=10 + i).astype(np.complex128)
            near = make_frame(profile, mmwcas, [Scatterer(0.3, 0, 1.0, 0.0, rng.uniform(-np.pi, np.pi))])
            amp = np.where(covered, 2000.0, 20.0) if fault else 20.0   # the layer: ~40 dB above the scene
            if fault:
                f[:, :, covered] *= 10 ** (-8.0 / 20)                  # its one-way loss on the covered receivers
            out.append((f + amp * near).astype(np.complex64))
        return np.array([antenna_levels(x, geometry=mmwcas, config=cfg) for x in out])

    ref = AntennaReference.fit(frames(4, False))
    ev = ref.window_evidence(frames(4, True))
    assert sorted(ev["attenuated_rx"]) == [3, 7] and ev["attenuated_tx"] == []
    assert ev["deficit_rx_db"][2] == pytest.approx(8.0, abs=1.0) and ev["deficit_rx_db"][6] == pytest.approx(8.0, abs=1.0)


def test_the_frequency_domain_window_equals_the_time_domain_definition(small_profile, mmwcas):
    cfg = FrontEndConfig.for_radar(small_profile)
    frame = (_frames(small_profile, mmwcas, 1)[0] + np.complex64(500 - 200j)).astype(np.complex64)   # an ADC offset
    np.testing.assert_allclose(antenna_levels(frame, geometry=mmwcas, config=cfg),
                               antenna_levels_ref(frame, geometry=mmwcas, config=cfg), rtol=0, atol=1e-3)


@pytest.mark.parametrize("lo,hi", [(0, 9), (1, 12), (5, 64)])
def test_the_fused_windowed_power_agrees_with_its_numpy_twin_at_every_bin_range(lo, hi):
    rng = np.random.default_rng(3)
    x = ((rng.standard_normal((5, 64, 24)) + 1j * rng.standard_normal((5, 64, 24))) * 300 + (40 - 7j)).astype(np.complex64)
    full = range_fft(x)
    fast, ref = hann_power(full, lo, hi), hann_power_ref(full, lo, hi)
    assert fast.shape == ref.shape == (hi - lo, 24) and fast.dtype == np.float32
    np.testing.assert_allclose(fast, ref, rtol=1e-4)
    windowed = (x - x.mean(axis=1, keepdims=True)) * (0.5 - 0.5 * np.cos(2 * np.pi * np.arange(64) / 64))[None, :, None]
    direct = (np.abs(np.fft.fft(windowed, axis=1)[:, lo:hi]) ** 2).mean(axis=0)
    np.testing.assert_allclose(fast, direct, rtol=1e-3, atol=1e-3 * direct.max())


def test_the_front_end_gives_the_same_levels_from_its_own_range_fft(small_profile, mmwcas):
    cfg = FrontEndConfig.for_radar(small_profile)
    frame = _frames(small_profile, mmwcas, 1)[0]
    ft = FrontEnd(small_profile, mmwcas, cfg).process(frame, antenna_bins=8)
    np.testing.assert_allclose(ft.antenna_levels, antenna_levels(frame, 8, mmwcas, cfg), rtol=0, atol=1e-6)
    assert FrontEnd(small_profile, mmwcas, cfg).process(frame).antenna_levels is None


def test_bad_frames_are_refused_with_the_place_named(small_profile, mmwcas):
    cfg = FrontEndConfig.for_radar(small_profile)
    good = _frames(small_profile, mmwcas, 1)[0]
    with pytest.raises(DataError, match="cap.bin frame 3.*expected a complex"):
        antenna_levels(good[:, :, :100], geometry=mmwcas, config=cfg, where="cap.bin frame 3")
    bad = good.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(DataError, match="NaN"):
        antenna_levels(bad, geometry=mmwcas, config=cfg, where="x")


def test_the_reference_round_trips_and_a_damaged_one_is_named(reference):
    assert AntennaReference.from_dict(reference.to_dict()) == reference
    d = reference.to_dict()
    del d["level_db"]
    with pytest.raises(DataError, match="bundle/antennas.json"):
        AntennaReference.from_dict(d, where="bundle/antennas.json")
    with pytest.raises(DataError, match="frames >= 2"):
        AntennaReference.fit(np.zeros((1, 28)))
    old = reference.to_dict()
    del old["range_window"]                                   # written before the levels had a range window
    with pytest.raises(DataError, match="rectangular range window.*fit the reference again"):
        AntennaReference.from_dict(old, where="bundle/antennas.json")
    old["range_window"] = "hann"                              # the symmetric Hann window of earlier levels
    with pytest.raises(DataError, match="a hann range window.*hann-periodic"):
        AntennaReference.from_dict(old, where="bundle/antennas.json")


def test_describe_groups_receivers_by_device_in_antenna_order_and_lists_transmitters():
    d_rx = [0.0] * 16
    for k, v in {2: 21.4, 3: 24.0, 4: 20.2, 5: 22.0, 9: 23.0}.items():
        d_rx[k - 1] = v
    ev = {"attenuated_rx": [3, 9, 5, 2, 4], "deficit_rx_db": d_rx,
          "attenuated_tx": [5, 4], "deficit_tx_db": [0.0] * 3 + [7.2, 6.9] + [0.0] * 7}
    text = describe(ev)
    assert "5 of 16 receivers (master RX2-RX4 (20-24 dB); slave1 RX5 (22 dB); slave2 RX9 (23 dB))" in text
    assert "2 of 12 transmitters (TX4-TX5, 7 dB)" in text
    assert "within the healthy reference" in describe({"attenuated_rx": [], "deficit_rx_db": [0.0] * 16,
                                                       "attenuated_tx": [], "deficit_tx_db": [0.0] * 12})


def test_a_single_chip_geometry_runs_through_the_same_code(small_profile):
    from scorelm.radar import CascadeGeometry

    g = CascadeGeometry.single_chip(3)
    ref = AntennaReference.fit(_levels(_frames(small_profile, g, 4), small_profile, g), n_rx=g.n_rx)
    assert (ref.n_rx, ref.n_tx) == (4, 3)
    ev = ref.window_evidence(_levels(_frames(small_profile, g, 3, seed0=50, rx_loss_db={1: 20.0}), small_profile, g))
    assert ev["attenuated_rx"] == [2] and ev["attenuated_tx"] == []
