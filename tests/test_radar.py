"""radar.py is the one source of truth for the chirp profile, the MMWCAS geometry and SCORE's token widths."""
import numpy as np
import pytest

from scorelm.radar import DEFAULT_GEOMETRY, DEFAULT_PROFILE, CascadeGeometry, ChirpProfile, TokenLayout


def test_default_profile_gives_the_cascade_format_resolutions():
    p = DEFAULT_PROFILE
    # cascade-format "Hardware": ~0.059 m range bins, ~15.2 m complex-sampling range, 540 us loops of 12 TX
    assert p.range_resolution_m == pytest.approx(0.0593, abs=5e-4)
    assert p.max_range_m == pytest.approx(15.18, abs=0.02)
    assert p.loop_time_s(12) == pytest.approx(540e-6)
    assert p.max_speed_m_s(12) == pytest.approx(p.wavelength_m / (4 * 540e-6))
    assert p.speed_resolution_m_s(12) * p.n_loops == pytest.approx(2 * p.max_speed_m_s(12))


def test_beat_frequency_and_bin_range_are_inverse_at_bin_centres():
    p = DEFAULT_PROFILE
    bins = np.arange(0, p.n_samples, 17)
    f = p.beat_frequency_hz(p.range_of_bin(bins))
    assert np.allclose(f * p.n_samples / p.sample_rate_hz, bins)        # frequency -> FFT bin


def test_mmwcas_has_192_virtual_channels_86_unique_azimuth_positions_and_four_disjoint_devices():
    g = DEFAULT_GEOMETRY
    assert (g.n_rx, g.n_tx, g.n_channels, g.channels_per_device) == (16, 12, 192, 48)
    v = g.virtual_positions
    assert v.shape == (192, 2)
    assert np.unique(v[v[:, 1] == 0, 0]).size == 86                    # TI's 86-element azimuth array
    owned = np.concatenate([g.device_channels(d) for d in range(g.n_devices)])
    assert np.array_equal(np.sort(owned), np.arange(192))
    assert g.device_channel_index.shape == (4, 48)
    assert g.channel(g.channel_slot[77], g.channel_rx[77]) == 77


def test_geometry_round_trips_through_its_dict():
    g = DEFAULT_GEOMETRY.with_tx_order(tuple(range(1, 13)))
    assert CascadeGeometry.from_dict(g.to_dict()) == g
    assert CascadeGeometry.single_chip(2).n_channels == 8


def test_token_layout_is_512_plus_54_with_contiguous_named_descriptor_slices():
    lay = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)
    assert (lay.seq_width, lay.temporal_width, lay.descriptor_width, lay.token_width) == (8, 512, 54, 566)
    sl = list(lay.descriptor_slices.values())
    assert sl[0].start == 0 and sl[-1].stop == lay.descriptor_width
    assert all(a.stop == b.start for a, b in zip(sl, sl[1:]))
    assert lay.descriptor_slices["legacy_geometry"].stop - lay.descriptor_slices["legacy_geometry"].start == lay.n_legacy


def test_token_slices_tile_the_whole_token_loop_iq_first_then_the_descriptor_groups():
    lay = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY)
    sl = lay.token_slices
    assert list(sl)[0] == "loop_iq" and sl["loop_iq"] == slice(0, 512)
    assert list(sl)[1:] == list(lay.descriptor_slices)
    parts = list(sl.values())
    assert parts[-1].stop == lay.token_width == 566 and all(a.stop == b.start for a, b in zip(parts, parts[1:]))
    assert sl["legacy_geometry"] == slice(563, 566)


@pytest.mark.parametrize("kwargs, field", [({"n_samples": 512}, "ADC"), ({"slope_hz_per_s": 0.0}, "slope_hz_per_s"),
                                           ({"n_loops": 1}, "n_loops")])
def test_invalid_chirp_profile_names_what_is_wrong(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ChirpProfile(**kwargs)


def test_geometry_with_the_wrong_rx_count_or_repeated_tx_is_rejected():
    with pytest.raises(ValueError, match="16 RX positions"):
        CascadeGeometry(rx_az=(0, 1, 2))
    with pytest.raises(ValueError, match="distinct TX"):
        DEFAULT_GEOMETRY.with_tx_order((1,) * 12)


@pytest.mark.parametrize("kwargs, field", [({"n_rx_spread": 3}, "n_rx_spread"), ({"n_rx_spread": 1}, "n_rx_spread"),
                                           ({"n_tx_spread": 4}, "n_tx_spread"), ({"max_peaks": 0}, "max_peaks"),
                                           ({"n_legacy": -1}, "n_legacy")])
def test_token_layout_with_an_impossible_width_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        TokenLayout(n_loops=64, n_devices=4, rx_per_device=4, **kwargs)


def test_token_layout_accepts_one_receiver_spread_per_device():
    lay = TokenLayout.for_radar(DEFAULT_PROFILE, DEFAULT_GEOMETRY, rx_spread=True)
    assert lay.n_rx_spread == 4 and lay.token_width == 570
