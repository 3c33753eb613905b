import numpy as np
import pytest

from scorelm.dsp import FrontEnd, FrontEndConfig, reference_process
from scorelm.dsp.reference import token_discrepancy
from scorelm.errors import DataError
from scorelm.radar import CascadeGeometry, ChirpProfile

from .conftest import Scatterer, make_frame


def _assert_same(fast, ref, temporal_width, atol=2e-3):
    assert np.array_equal(fast.peaks, ref.peaks)
    assert np.array_equal(fast.mask, ref.mask)
    assert fast.quality_ok == ref.quality_ok
    assert fast.fallback_used == ref.fallback_used
    assert fast.tokens.dtype == np.float32 and fast.tokens.shape == ref.tokens.shape
    t_err, d_err = token_discrepancy(fast.tokens, ref.tokens, temporal_width)
    assert t_err < 1e-3 and d_err < atol
    np.testing.assert_array_equal(fast.tokens[~fast.mask], 0)
    np.testing.assert_allclose(fast.rd_maps, ref.rd_maps, atol=1e-2)
    assert fast.noise_floor_db == pytest.approx(ref.noise_floor_db, abs=1e-3)


def _scene(rng, n):
    return [Scatterer(rng.uniform(9, 126), rng.uniform(-20, 20), rng.uniform(2, 30), rng.uniform(-0.8, 0.8),
                      rng.uniform(0, 6.28)) for _ in range(n)]


def test_fast_front_end_matches_the_reference_on_an_mmwcas_frame():
    profile, geo = ChirpProfile(), CascadeGeometry.mmwcas()
    rng = np.random.default_rng(7)
    scene = _scene(rng, 6) + [Scatterer(40, 0, 20.0, 0.1), Scatterer(70, 5, 8.0, -0.4)]
    frame = make_frame(profile, geo, scene, noise_std=0.5, seed=1)
    fast = FrontEnd(profile, geo).process(frame, 0.8)
    ref = reference_process(frame, 0.8, profile, geo)
    assert fast.tokens.shape == (16, 566) and fast.rd_maps.shape == (4, 64, 120)
    assert fast.peaks.dtype == np.int16 and fast.mask.dtype == bool
    assert fast.mask.sum() >= 8
    _assert_same(fast, ref, 512)
    np.testing.assert_allclose(fast.tokens[:4], ref.tokens[:4], rtol=1e-3, atol=2e-3)   # strong peaks


_CASE_SETTINGS = {"fixed_device_order": {"device_order": "fixed"}, "rx_spread": {"rx_spread": True},
                  "rx_spread_zero_device": {"rx_spread": True}, "tx_spread": {"rx_spread": True, "tx_spread": True},
                  "tx_spread_zero_tx": {"tx_spread": True}, "strongest_peak_phase": {"rx_phase_reference": "strongest_peak"}}


@pytest.mark.parametrize("case", ["fallback", "zero_device", "single_chip", "nan_speed", "fixed_device_order",
                                  "rx_spread", "rx_spread_zero_device", "tx_spread", "tx_spread_zero_tx",
                                  "strongest_peak_phase"])
def test_fast_front_end_matches_the_reference_on_small_frames(small_profile, mmwcas, case):
    geo = CascadeGeometry.single_chip(3) if case == "single_chip" else mmwcas
    cfg = FrontEndConfig.for_radar(small_profile, **_CASE_SETTINGS.get(case, {}))
    rng = np.random.default_rng(11)
    scene = [] if case == "fallback" else [Scatterer(rng.uniform(3, 31), rng.uniform(-7, 7), rng.uniform(1, 5),
                                                      rng.uniform(-0.5, 0.5)) for _ in range(5)]
    frame = make_frame(small_profile, geo, scene, noise_std=0.3, seed=2)
    if case in ("zero_device", "rx_spread_zero_device"):
        frame[:, :, geo.device_channels(1)] = 0
    if case == "rx_spread":
        frame[:, :, [geo.channel(t, 2) for t in range(geo.n_tx)]] *= 0.1            # one weak receiver (RX 2)
    if case == "tx_spread":
        frame[:, :, [geo.channel(1, rx) for rx in range(geo.n_rx)]] *= 0.2           # one weak TX slot
    if case == "tx_spread_zero_tx":
        frame[:, :, [geo.channel(2, rx) for rx in range(geo.n_rx)]] = 0               # one silent TX slot: the clip
    speed = np.nan if case == "nan_speed" else 0.2
    fast = FrontEnd(small_profile, geo, cfg).process(frame, speed)
    ref = reference_process(frame, speed, small_profile, geo, cfg)
    assert fast.fallback_used == (case == "fallback")
    _assert_same(fast, ref, small_profile.n_loops * 2 * geo.n_devices, atol=5e-3)


def test_process_many_stacks_frames_in_order(small_frontend, small_profile, mmwcas):
    frames = np.stack([make_frame(small_profile, mmwcas, [Scatterer(8 + 4 * i, i, 10.0)], 0.01) for i in range(3)])
    batch = small_frontend.process_many(frames, [0.1, np.nan, 0.3])
    assert len(batch) == 3 and batch.tokens.shape == (3, 16, small_frontend.layout.token_width)
    assert batch.rd_maps.shape == (3, mmwcas.n_devices, small_profile.n_loops, small_frontend.n_range_bins)
    for i in range(3):
        one = small_frontend.process(frames[i], [0.1, np.nan, 0.3][i])
        np.testing.assert_array_equal(batch.tokens[i], one.tokens)
        np.testing.assert_array_equal(batch.peaks[i], one.peaks)
    assert batch.quality_ok.all() and not batch.fallback_used.any()
    with pytest.raises(DataError, match="ego_speeds_m_s"):
        small_frontend.process_many(frames, [0.1])


def test_config_defaults_hash_and_validation():
    cfg = FrontEndConfig()
    assert (cfg.range_bin_lo, cfg.range_bin_hi, cfg.threshold_db, cfg.max_peaks) == (8, 128, 12.0, 16)
    assert FrontEndConfig.for_profile("ci") == cfg and FrontEndConfig.for_radar(ChirpProfile()) == cfg
    assert cfg.config_hash() == FrontEndConfig().config_hash() and len(cfg.config_hash()) == 12
    assert cfg.config_hash() != FrontEndConfig(threshold_db=10.0).config_hash()
    # a setting added later is left out at the paper's value, so earlier stores keep their settings and hash
    assert "device_order" not in cfg.to_dict() and cfg.config_hash() == "7e4a2e2f9c42"
    assert FrontEndConfig(device_order="fixed").to_dict()["device_order"] == "fixed"
    assert FrontEndConfig(device_order="fixed").config_hash() != cfg.config_hash()
    with pytest.raises(ValueError, match="device_order"):
        FrontEndConfig(device_order="descending")
    assert "rx_spread" not in cfg.to_dict() and FrontEndConfig(rx_spread=True).to_dict()["rx_spread"] is True
    assert FrontEndConfig(rx_spread=True).config_hash() != cfg.config_hash()
    with pytest.raises(ValueError, match="rx_spread"):
        FrontEndConfig(rx_spread="yes")
    assert "tx_spread" not in cfg.to_dict() and FrontEndConfig(tx_spread=True).to_dict()["tx_spread"] is True
    assert len({FrontEndConfig(tx_spread=True).config_hash(), FrontEndConfig(rx_spread=True).config_hash(),
                FrontEndConfig(rx_spread=True, tx_spread=True).config_hash(), cfg.config_hash()}) == 4
    with pytest.raises(ValueError, match="tx_spread"):
        FrontEndConfig(tx_spread=1)
    assert "rx_phase_reference" not in cfg.to_dict()
    relative = FrontEndConfig(rx_phase_reference="strongest_peak")
    assert relative.to_dict()["rx_phase_reference"] == "strongest_peak" and relative.config_hash() != cfg.config_hash()
    with pytest.raises(ValueError, match="rx_phase_reference must be one of"):
        FrontEndConfig(rx_phase_reference="reference")
    with pytest.raises(ValueError):
        FrontEndConfig(range_bin_lo=130, range_bin_hi=128)
    with pytest.raises(ValueError):
        FrontEndConfig(neighbourhood=4)
    with pytest.raises(ValueError, match="range_bin_hi"):
        FrontEnd(ChirpProfile(n_samples=64, n_loops=16), CascadeGeometry.mmwcas(), FrontEndConfig())
    with pytest.raises(ValueError, match="response_half_width"):
        FrontEnd(config=FrontEndConfig(response_half_width=3))
    with pytest.raises(ValueError, match="unknown profile"):
        FrontEndConfig.for_profile("huge")


def test_later_and_reordering_settings_take_the_paper_values_from_the_config_defaults():
    from scorelm.dsp.frontend import LATER_SETTINGS, REORDERING_SETTINGS, FrontEndConfig, paper_settings

    paper = paper_settings()
    assert set(REORDERING_SETTINGS) <= set(LATER_SETTINGS) <= set(paper)
    assert all(name not in FrontEndConfig().to_dict() for name in LATER_SETTINGS)
    assert FrontEndConfig(device_order="fixed").to_dict()["device_order"] == "fixed"
    assert paper["device_order"] == "sorted" and paper["rx_spread"] is False and paper["tx_spread"] is False
